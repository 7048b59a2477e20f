"""Benchmark: a 20-minute clip at 120 fps (144,000 frames) retargeted end to end through the CLI.

The clip is the shared iClone clips resampled to 120 fps and concatenated
(``evaluation.long_clip``), written as BVH; ``refm retarget`` runs in a
subprocess (``--refine direct`` by default) while this script samples the
resident memory of its whole process tree (the solve's worker processes
included) every 0.2 s. Prints a JSON line and a table: frames, wall time,
peak memory (tree total and largest process).

    python -m evaluation.bench_long_clip [--data DIR] [--seconds 1200] [--fps 120] [--refine direct|none]
                                         [--target CHAR.glb] [--report]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from refm_opt.cli import demo_files
from refm_opt.data_paths import shared_data
from refm_opt.io.bvh import write_bvh

from evaluation.long_clip import long_clip
from evaluation.script import run_script


def _tree_rss(pid: int) -> tuple[int, int]:
    """(sum, max) resident set size in bytes over ``pid`` and its descendants (Linux /proc)."""
    total = largest = 0
    stack = [pid]
    while stack:
        p = stack.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                rss = next((int(line.split()[1]) * 1024 for line in fh if line.startswith("VmRSS:")), 0)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    stack.extend(int(c) for c in fh.read().split())
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        total += rss
        largest = max(largest, rss)
    return total, largest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", help="shared data folder (default $REFM_DATA or ../shared/data)")
    p.add_argument("--seconds", type=float, default=1200.0)
    p.add_argument("--fps", type=float, default=120.0)
    p.add_argument("--refine", default="direct")
    p.add_argument("--target", help="target character (default: the embedded demo character)")
    p.add_argument("--report", action="store_true", help="also write the report (its metrics over every frame)")
    args = p.parse_args(argv)
    data = shared_data(args.data)
    target = args.target or str(demo_files()[1])
    skeleton, motion, channels = long_clip(data, args.fps, args.seconds)
    with tempfile.TemporaryDirectory(prefix="refm_long_") as tmp:
        clip = Path(tmp) / "long.bvh"
        write_bvh(clip, skeleton, motion, channels, units="cm")
        cmd = [sys.executable, "-m", "refm_opt.cli", "retarget", str(clip), "--target", target, "-o",
               str(Path(tmp) / "out.bvh"), "--refine", args.refine]
        if args.report:
            cmd += ["--report", str(Path(tmp) / "report.json")]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd)
        peak_total = peak_one = 0
        while proc.poll() is None:
            total, one = _tree_rss(proc.pid)
            peak_total, peak_one = max(peak_total, total), max(peak_one, one)
            time.sleep(0.2)
        wall = time.perf_counter() - t0
    row = {"frames": motion.num_frames, "fps": args.fps, "refine": args.refine, "report": args.report,
           "exit": proc.returncode, "wall_s": round(wall, 1), "peak_rss_total_gb": round(peak_total / 1e9, 2),
           "peak_rss_process_gb": round(peak_one / 1e9, 2)}
    print(json.dumps(row))
    print(f"{'frames':>8s} {'refine':>7s} {'report':>6s} {'wall s':>8s} {'peak GB (tree)':>15s} {'peak GB (one)':>14s}")
    print(f"{row['frames']:8d} {args.refine:>7s} {str(args.report):>6s} {row['wall_s']:8.1f} "
          f"{row['peak_rss_total_gb']:15.2f} {row['peak_rss_process_gb']:14.2f}")
    return proc.returncode


if __name__ == "__main__":
    run_script(main)
