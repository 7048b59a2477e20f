"""Held-out evaluation of a semantic encoder: the report's appendix table and a 2-D projection plot.

Loads (or builds) the training set the encoder was trained on, from the
shared data and a cache folder, embeds every held-out (test) view, prints
the statistics of ``learned.heldout`` as a JSON line and a table, and saves
a PCA projection of the held-out embeddings coloured by motion identity.
Usage::

    python -m evaluation.encoder_eval --cache DIR [--checkpoint PATH] [--plot FILE.png] [--data DIR] [--other-set]

The checkpoint defaults to the packaged encoder; a training set whose
manifest hash differs from the checkpoint's is refused (its test split
might not be the held-out one), unless ``--other-set`` says that only the
views changed (the same clips and split settings, views made by newer code).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from learned.character_pool import training_bodies
from learned.checkpoint import load_encoder
from learned.heldout import embed_views, embedding_statistics, statistics_table
from learned.shipped import shipped_encoder_path
from learned.training_set import TrainingSetConfig, build_training_set
from refm_opt.data_paths import shared_clips, shared_data
from evaluation.script import run_script


def projection_plot(z: np.ndarray, identity: np.ndarray, path: Path, max_identities: int = 20) -> None:
    """Scatter of the first two principal components of ``z`` (N, D), one colour per identity (the first few)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    centred = z - z.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    xy = centred @ vt[:2].T
    shown = np.unique(identity)[:max_identities]
    fig, ax = plt.subplots(figsize=(6, 6))
    cmap = plt.get_cmap("tab20")
    for k, ident in enumerate(shown):
        sel = identity == ident
        ax.scatter(xy[sel, 0], xy[sel, 1], s=12, color=cmap(k % 20))
    ax.set_title(f"held-out embeddings (PCA), {shown.size} motions x their characters")
    ax.set_xlabel("PC 1")
    ax.set_ylabel("PC 2")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", required=True, help="training-set cache folder (as given to refm train-encoder)")
    ap.add_argument("--checkpoint", default=str(shipped_encoder_path()), help="encoder (default: the packaged one)")
    ap.add_argument("--plot", default="heldout_projection.png", help="where to save the projection plot")
    ap.add_argument("--data")
    ap.add_argument("--random-characters", type=int, default=6)
    ap.add_argument("--variants", type=int, default=32)
    ap.add_argument("--jobs", type=int, default=2, help="processes building a missing set")
    ap.add_argument("--other-set", action="store_true",
                    help="evaluate on a set whose hash differs from the encoder's (e.g. views made by newer code): "
                         "the held-out clips are the same while the clips and split settings are")
    args = ap.parse_args(argv)
    model, meta = load_encoder(args.checkpoint)
    data = shared_data(args.data)
    clips = shared_clips(data)
    ts = build_training_set(clips, training_bodies(data, clips, args.random_characters, args.variants), args.cache,
                            TrainingSetConfig(window_frames=meta["training"]["window_frames"]), workers=args.jobs)
    if ts.manifest_hash != meta["training"]["manifest_hash"]:
        message = (f"the training set ({ts.manifest_hash[:12]}) is not the one the encoder was trained on "
                   f"({meta['training']['manifest_hash'][:12]})")
        if not args.other_set:
            raise SystemExit(message + "; --other-set evaluates anyway")
        print(message + ": evaluating on it anyway (--other-set)")
    views = ts.views("test")
    z = embed_views(model, ts, views)
    stats = embedding_statistics(z, ts.identity[views], ts.character[views])
    print(json.dumps({"checkpoint": args.checkpoint, **stats}))
    print(statistics_table(stats))
    projection_plot(z, ts.identity[views], Path(args.plot))
    print(f"wrote {args.plot}")


if __name__ == "__main__":
    run_script(main)
