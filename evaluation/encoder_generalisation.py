"""Does the semantic encoder generalise to bodies it has never seen, without turning lenient?

For each checkpoint (the packaged encoder by default; several compare side
by side) and each held-out set, prints the embedding statistics
(``learned.heldout.embedding_statistics``: positives, negatives) and the
motion checks (``learned.heldout.motion_checks``: Sem_sim of copy and ik,
of mirrored, frozen-arm, shifted and other-clip motions, cross-body top-1
retrieval), as JSON lines and one table. The sets, both on the test clips
of the encoder's split by clip:

- ``training bodies``: the held-out clips on the bodies trained on
  (``learned.character_pool.training_bodies``), the encoder's own table;
- ``held-out bodies``: the same clips on the held-out body family
  (``learned.character_pool.heldout_bodies``: the Quaternius characters and
  extreme variants), which no training body resembles.

Usage::

    python -m evaluation.encoder_generalisation --cache DIR [--checkpoint PATH ...] [--data DIR] [--jobs N]

``--cache`` is the training-set cache ``refm train-encoder`` used (default
``OUTPUT/cache``); the held-out bodies' set is cached beside it
(``DIR_heldout_bodies``). Both are built when missing (minutes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from learned.character_pool import heldout_bodies, training_bodies
from learned.checkpoint import load_encoder
from learned.heldout import embed_views, embedding_statistics, motion_checks
from learned.shipped import shipped_encoder_path
from learned.training_set import TrainingSetConfig, build_training_set
from refm_opt.data_paths import shared_clips, shared_data
from evaluation.script import run_script

ROWS = (("positive_cos", "positives (same motion, other body)"), ("negative_cos", "negatives (other motion)"),
        ("copy", "Sem_sim copy"), ("ik", "Sem_sim ik"), ("mirrored", "Sem_sim mirrored (wrong)"),
        ("frozen_arm", "Sem_sim right arm frozen (wrong)"), ("shifted", "Sem_sim shifted 0.5 s (wrong)"),
        ("other_clip", "Sem_sim another clip (wrong)"), ("retrieval_top1", "cross-body top-1 retrieval"))


def evaluate(checkpoint: str, sets: dict) -> dict[str, dict]:
    """Set name -> the statistics and checks of ``checkpoint`` on that set's test split."""
    model, _ = load_encoder(checkpoint)
    out = {}
    for name, ts in sets.items():
        views = ts.views("test")
        stats = embedding_statistics(embed_views(model, ts, views), ts.identity[views], ts.character[views])
        out[name] = {**stats, **motion_checks(model, ts, "test")}
    return out


def checkpoint_labels(checkpoints: list[str]) -> dict[str, str]:
    """Checkpoint path -> the fewest trailing path parts that tell it from the others (``run/encoder``)."""
    parts = {c: Path(c).parts for c in checkpoints}
    for n in range(1, max((len(p) for p in parts.values()), default=1) + 1):
        labels = {c: "/".join(p[-n:]) for c, p in parts.items()}
        if len(set(labels.values())) == len(labels):
            return labels
    return {c: c for c in checkpoints}


def table(results: dict[str, dict[str, dict]]) -> str:
    """Markdown: one row per statistic, one column per (checkpoint, set)."""
    columns = [(c, s) for c, per_set in results.items() for s in per_set]
    label = checkpoint_labels(list(results))
    head = "| statistic | " + " | ".join(f"{label[c]}, {s}" for c, s in columns) + " |"
    lines = [head, "|---|" + "---:|" * len(columns)]
    for key, label in ROWS:
        cells = [results[c][s].get(key) for c, s in columns]
        lines.append(f"| {label} | " + " | ".join("" if v is None else f"{v:.4f}" for v in cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", required=True, help="training-set cache folder (as refm train-encoder used)")
    ap.add_argument("--checkpoint", action="append", help="encoder (repeat to compare; default: the packaged one)")
    ap.add_argument("--data")
    ap.add_argument("--random-characters", type=int, default=6)
    ap.add_argument("--variants", type=int, default=32)
    ap.add_argument("--jobs", type=int, default=2, help="processes building a missing set")
    args = ap.parse_args(argv)
    checkpoints = args.checkpoint or [str(shipped_encoder_path())]
    windows = {load_encoder(c)[1]["training"]["window_frames"] for c in checkpoints}
    if len(windows) != 1:
        raise SystemExit(f"the checkpoints use different window lengths {sorted(windows)}: compare them one at a time")
    config = TrainingSetConfig(window_frames=windows.pop())
    data = shared_data(args.data)
    clips = shared_clips(data)
    cache = Path(args.cache)
    sets = {
        "training bodies": build_training_set(
            clips, training_bodies(data, clips, args.random_characters, args.variants), cache, config,
            workers=args.jobs),
        "held-out bodies": build_training_set(clips, heldout_bodies(data), cache.with_name(cache.name + "_heldout_bodies"),
                                              config, workers=args.jobs),
    }
    results = {}
    for c in checkpoints:
        results[c] = evaluate(c, sets)
        for name, row in results[c].items():
            print(json.dumps({"checkpoint": c, "set": name, **row}))
    print(table(results))


if __name__ == "__main__":
    run_script(main)
