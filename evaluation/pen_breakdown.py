"""Where standard Pen comes from: penetrating vertex-frames per query group and band, per method.

Each query group of the Pen metric (the arms, the legs, the head;
``refm_opt.body_regions``) is split into its *near* band (the query vertices
the strict variant skips: within ``PenConfig.query_radius`` x root bone
length of the group's root joint) and its *far* band. For every method the
script counts penetrating vertex-frames per group and band over clips x
preset characters (the dataset protocol: first ``--max-frames`` frames at
``--fps``), and prints each one's share of the baseline's total and the
change against the baseline. Usage::

    python -m evaluation.pen_breakdown [--clips 8] [--presets average,heavy,...] [--methods copy,ik]
        [--characters DIR] [--data DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from evaluation.penetration import PenetrationMetric
from refm_opt.data_paths import character_files, shared_clips, shared_data, spread
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.pipeline import RetargetOptions, retarget


def group_band_counts(metric: PenetrationMetric, penetrating: np.ndarray) -> dict[tuple[str, str], int]:
    """Penetrating vertex-frames per (group, band) from (T, V) standard-Pen flags."""
    out = {}
    for g, sets in metric.groups.items():
        near = ~sets.strict_query
        out[(g, "near")] = int(penetrating[:, sets.query[near]].sum())
        out[(g, "far")] = int(penetrating[:, sets.query[~near]].sum())
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--clips", type=int, default=8, help="clips spread over the shared set")
    ap.add_argument("--presets", default="average,heavy,petite_female,toddler")
    ap.add_argument("--methods", default="copy,ik", help="init[+refine] names; the first is the baseline")
    ap.add_argument("--max-frames", type=int, default=120)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--characters", help="folder for the generated preset characters (default: ./characters)")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    clips = spread(shared_clips(data), args.clips)
    chars = character_files(data, Path(args.characters or "characters"), presets_only=True)
    methods = args.methods.split(",")
    totals: dict[str, dict[tuple[str, str], int]] = {m: {} for m in methods}
    jobs = [(p, c) for p in args.presets.split(",") for c in clips]
    metrics: dict[str, PenetrationMetric] = {}
    targets = {}
    for preset, clip_path in tqdm(jobs, desc="pairs", unit="pair"):
        if preset not in targets:
            targets[preset] = load_target(chars[preset])
        tgt, clip = targets[preset], load_clip(clip_path)
        frames = f"0:{int(np.floor((args.max_frames - 1) * clip.motion.fps / args.fps + 1e-6)) + 1}"
        for method in methods:
            init, _, refine = method.partition("+")
            r = retarget(clip, tgt, RetargetOptions(init=init, refine=refine or "none", frames=frames, fps=args.fps))
            if preset not in metrics:
                metrics[preset] = PenetrationMetric(tgt.character, r.pair.target.mapping)
            flags = metrics[preset].evaluate(r.motion, keep_flags=True).penetrating
            for key, n in group_band_counts(metrics[preset], flags).items():
                totals[method][key] = totals[method].get(key, 0) + n
    base = methods[0]
    whole = max(sum(totals[base].values()), 1)
    keys = sorted(totals[base])
    print(f"\n{'group':10s} {'band':5s} " + " ".join(f"{m:>14s}" for m in methods) + f" {'share':>7s}"
          + "".join(f" {m + ' vs ' + base:>18s}" for m in methods[1:]))
    for key in keys:
        b = totals[base][key]
        row = {"group": key[0], "band": key[1], "share_of_baseline": b / whole,
               **{m: totals[m][key] for m in methods}}
        print(json.dumps(row))
        changes = "".join(f" {100.0 * (totals[m][key] - b) / max(b, 1):+17.2f}%" for m in methods[1:])
        print(f"{key[0]:10s} {key[1]:5s} " + " ".join(f"{totals[m][key]:14d}" for m in methods)
              + f" {100.0 * b / whole:6.1f}%" + changes)
    print("(penetrating vertex-frames of standard Pen; share: of the baseline's total; near: the query vertices "
          "the strict variant skips)")


if __name__ == "__main__":
    main()
