"""Batch throughput: per-item time by method, backend and worker count, and what the metrics cost.

Runs ``refm batch``'s ``run_batch`` on shared clips at their own lengths
onto preset characters, each configuration into a fresh folder (nothing
resumed), with one window length for the direct refinement (``--window``,
so each target's Functions are built once per worker) and metrics off.
Per configuration it prints a JSON line: wall time, items, frames, when the
first item was done, the time per item and per 120 frames (wall time over
the clip frames / 120), the steady-state time per 120 frames (from the
moment every worker has done one item to the last item: the throughput
once start-up is behind, what a long batch sees), and the speed-ups of both
against the same method with one local worker. Then one run with
``--metrics all`` on copy (on ``--metric-clips`` of the clips) gives the
metrics' own cost per item and per 120 frames, and the Pen metric's share of it. A readable table follows. Usage::

    python -m evaluation.bench_batch [--clips 8] [--targets 2] [--methods copy,ik,ik+direct] [--jobs 1,2]
        [--backends local,ray] [--window 120] [--metric-clips 2] [--data DIR] [-o DIR]

Worker start-up (imports, the first builds) is inside the wall time: it is
the overhead a batch pays, amortised over its items.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from refm_opt.batch.items import expand_items
from refm_opt.batch.runner import run_batch
from refm_opt.batch.worker import BatchSettings
from refm_opt.data_paths import ensure_character_files, shared_clips, shared_data, spread
from evaluation.script import run_script

PER_FRAMES = 120


def measure(items, folder: Path, settings: BatchSettings, jobs: int, backend: str) -> dict:
    """One fresh batch run: wall time, items, frames and the per-item and per-120-frame times."""
    shutil.rmtree(folder, ignore_errors=True)
    result = run_batch(items, folder, settings, jobs, backend, progress=False)
    ok = [r for r in result.rows if r["ok"]]
    frames = sum(r["frames"] for r in ok)
    # Steady state: from the moment every worker has done one item (start-up behind: workers start at different
    # times, so not simply the jobs-th row) to the last row, over the rows done after it.
    started = max(min(r["done_s"] for r in result.rows if r["worker"] == w) for w in {r["worker"] for r in result.rows})
    later = [r for r in result.rows if r["done_s"] > started]
    steady_frames = sum(r.get("frames") or 0 for r in later)
    steady_s = result.rows[-1]["done_s"] - started if later else float("nan")
    return {"items": len(result.rows), "failed": len(result.failed), "frames": frames, "wall_s": result.wall_s,
            "first_row_s": result.rows[0]["done_s"] if result.rows else None,
            "s_per_item": result.wall_s / max(len(result.rows), 1),
            "s_per_120_frames": result.wall_s / max(frames / PER_FRAMES, 1e-9),
            "steady_s_per_120_frames": steady_s / max(steady_frames / PER_FRAMES, 1e-9),
            "metrics_s_per_item": sum(r.get("metrics_s") or 0.0 for r in ok) / max(len(ok), 1),
            "metrics_s_per_120_frames": sum(r.get("metrics_s") or 0.0 for r in ok) / max(frames / PER_FRAMES, 1e-9),
            "pen_metric_s_per_120_frames": sum(r.get("pen_metric_s") or 0.0 for r in ok) / max(frames / PER_FRAMES, 1e-9)}


def _table(rows: list[dict]) -> str:
    cols = ("method", "backend", "jobs", "metrics", "items", "frames", "wall_s", "first_row_s", "s_per_item",
            "s_per_120_frames", "speedup_vs_1", "steady_s_per_120_frames", "steady_speedup_vs_1", "metrics_s_per_120_frames",
            "pen_metric_s_per_120_frames")
    lines = ["| " + " | ".join(cols) + " |", "|---|---|---:|---|" + "---:|" * (len(cols) - 4)]
    for r in rows:
        lines.append("| " + " | ".join("" if r.get(c) is None else (f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]))
                                       for c in cols) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--clips", type=int, default=8, help="shared clips spread over the set (their own lengths)")
    ap.add_argument("--targets", type=int, default=2, help="preset characters")
    ap.add_argument("--methods", default="copy,ik,ik+direct")
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--backends", default="local", help="local, ray or local,ray")
    ap.add_argument("--window", type=int, default=120, help="direct refinement window (frames)")
    ap.add_argument("--metric-clips", type=int, default=2, help="clips of the --metrics all run (on copy; 0: none)")
    ap.add_argument("-o", "--output", help="work folder (default: a temporary one, removed at the end)")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    work = Path(args.output) if args.output else Path(tempfile.mkdtemp(prefix="refm_bench_batch_"))
    characters = ensure_character_files(data, work / "characters", presets_only=True)
    targets = [str(p) for p in list(characters.values())[:args.targets]]
    clips = [str(c) for c in spread(shared_clips(data), args.clips)]
    rows = []
    try:
        for method in args.methods.split(","):
            items = expand_items(clips, targets, [method])
            single = None
            for backend in args.backends.split(","):
                for jobs in (int(j) for j in args.jobs.split(",")):
                    settings = BatchSettings(window=args.window, metrics="none")
                    row = {"method": method, "backend": backend, "jobs": jobs, "metrics": "none",
                           **measure(items, work / "run", settings, jobs, backend)}
                    if backend == "local" and jobs == 1:
                        single = row
                    row["speedup_vs_1"] = None if single is None else single["wall_s"] / row["wall_s"]
                    row["steady_speedup_vs_1"] = (None if single is None else
                                                  single["steady_s_per_120_frames"] / row["steady_s_per_120_frames"])
                    rows.append(row)
                    print(json.dumps(row), flush=True)
        if args.metric_clips > 0:
            items = expand_items(clips[:args.metric_clips], targets, ["copy"])
            row = {"method": "copy", "backend": "local", "jobs": 1, "metrics": "all",
                   **measure(items, work / "run", BatchSettings(window=args.window, metrics="all"), 1, "local")}
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        if not args.output:
            shutil.rmtree(work, ignore_errors=True)
    print(_table(rows))


if __name__ == "__main__":
    run_script(main)
