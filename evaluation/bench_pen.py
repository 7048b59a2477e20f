"""Benchmark: Pen time for a 60-frame clip on the largest characters (generated MPFB2 and Quaternius).

Prints one JSON line per character and a table (best and median of
``--repeats`` runs, the naive reference on two frames for scale). Usage::

    python -m evaluation.bench_pen [--data DIR] [--repeats 5] [--frames 60]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from refm_opt.data_paths import ensure_character_files, shared_data
from evaluation.penetration import PenetrationMetric
from refm_opt.cli import demo_files
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.pipeline import RetargetOptions, retarget
from evaluation.script import run_script


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    clip = load_clip(demo_files()[0])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        chars = ensure_character_files(data, Path(tmp))
        for name in ("slim_tall", "Superhero_Female_FullBody"):
            target = load_target(chars[name])
            result = retarget(clip, target, RetargetOptions(frames=f"0:{args.frames}"))
            t = time.perf_counter()
            metric = PenetrationMetric(target.character, result.pair.target.mapping)
            setup = time.perf_counter() - t
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                pen = metric.evaluate(result.motion)
                times.append(time.perf_counter() - t)
            nq = metric.num_query[0]
            rows.append({"character": name, "vertices": target.character.num_vertices, "query_vertices": nq,
                         "frames": result.motion.num_frames, "setup_s": setup, "best_s": min(times),
                         "median_s": statistics.median(times), **pen.as_dict()})
    for r in rows:
        print(json.dumps(r))
    print(f"\n{'character':28s} {'V':>6s} {'query':>6s} {'T':>4s} {'setup s':>8s} {'best s':>7s} {'median s':>9s} "
          f"{'limb Pen':>8s} {'strict':>7s} {'Pen':>6s}")
    for r in rows:
        print(f"{r['character']:28s} {r['vertices']:6d} {r['query_vertices']:6d} {r['frames']:4d} {r['setup_s']:8.3f} "
              f"{r['best_s']:7.3f} {r['median_s']:9.3f} {r['pen_limb']:8.4f} {r['pen_strict']:7.4f} {r['pen']:6.3f}")


if __name__ == "__main__":
    run_script(main)
