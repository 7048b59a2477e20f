"""The learned package's extensions of ``refm``: ``train-encoder`` and the default semantic encoder.

``refm train-encoder -o DIR`` builds the training set from the shared data
(``--data``, ``$REFM_DATA`` or ``../shared/data``) on the training bodies
(``learned.character_pool.training_bodies``) with a cache (``--cache``,
default ``DIR/cache``), trains, keeps a checkpoint (``--keep``) as
``DIR/encoder.safetensors`` + ``.json``, prints the held-out table and
writes it to ``DIR/heldout.json``; ``--install`` copies the checkpoint over
the packaged one. ``--epochs``, ``--temperature``, ``--hard-negatives``,
``--keep`` and ``--positives`` override ``learned.train_encoder.TrainConfig``'s. ``--quick``
trains a tiny encoder on the embedded demo clip and character (no shared
data) in well under a minute.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from refm_opt.plugins import Registry
from refm_opt.digests import file_digest, source_digest


def configure_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, help="output folder (checkpoint, resume state, held-out table)")
    p.add_argument("--data", help="shared data folder (default: $REFM_DATA or ../shared/data)")
    p.add_argument("--cache", help="training-set cache folder (default: OUTPUT/cache)")
    p.add_argument("--random-characters", type=int, default=6, help="random MPFB2 shape mixes besides the presets")
    p.add_argument("--variants", type=int, default=32,
                   help="bodies made from the presets and mixes (limbs scaled, rest arms, joints missing)")
    p.add_argument("--jobs", type=int, default=2, help="processes building the training set")
    p.add_argument("--epochs", type=int, help="override the number of epochs")
    p.add_argument("--temperature", type=float, help="override the contrastive loss's temperature (default 0.05; the report's 0.1)")
    p.add_argument("--hard-negatives", type=int,
                   help="override the wrong motions per batch (mirrored, arm frozen, 0.5 s later; default 128, "
                        "at most one per window of the batch)")
    p.add_argument("--keep", help="checkpoint kept: last (the last epoch's; default) or best (lowest validation loss)")
    p.add_argument("--positives", help="the loss's positives averaged outside the log (L_out; default) or inside (the report's)")
    p.add_argument("--quick", action="store_true", help="tiny run on the embedded demo data (tests)")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if OUTPUT/resume.pt exists")
    p.add_argument("--install", action="store_true", help="copy the kept checkpoint over the packaged encoder")


def quick_inputs() -> tuple[list[Path], dict]:
    """The embedded demo clip and three characters made from the demo one (itself, 0.7x and 1.3x; no mesh)."""
    from refm_opt.cli import demo_files
    from refm_opt.io.loaders import LoadedTarget, load_target

    clip, character = demo_files()
    avg = load_target(character)
    chars = {"average": avg}
    for name, f in (("small", 0.7), ("large", 1.3)):
        chars[name] = LoadedTarget(Path(f"{name}.glb"), avg.skeleton.scaled(f), None)
    return [clip], chars


QUICK_ENCODER = dict(layers=1, hidden=32, heads=2, mlp=64, embed_dim=16, patch_frames=5)


def run_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from learned.character_pool import training_bodies
    from learned.checkpoint import install_checkpoint, load_encoder
    from learned.shipped import shipped_encoder_path
    from learned.encoder import EncoderConfig
    from learned.heldout import heldout_statistics, statistics_table
    from learned.train_encoder import QUICK, TrainConfig, train_encoder
    from learned.training_set import TrainingSetConfig, build_training_set
    from refm_opt.data_paths import shared_clips, shared_data
    from refm_opt.errors import InputError
    from refm_opt.io.atomic import atomic_write_text

    out = Path(args.output)
    if args.quick:
        clips, chars = quick_inputs()
        set_config = TrainingSetConfig(window_frames=20, split="window", val_fraction=0.25, test_fraction=0.15)
        encoder, train = EncoderConfig(**QUICK_ENCODER), QUICK
    else:
        data = shared_data(args.data)
        clips = shared_clips(data)
        chars = training_bodies(data, clips, args.random_characters, args.variants)
        set_config, encoder, train = TrainingSetConfig(), EncoderConfig(), TrainConfig()
    overrides = {"epochs": args.epochs, "temperature": args.temperature, "hard_negatives": args.hard_negatives,
                 "keep": args.keep, "positives": args.positives}
    try:
        train = replace(train, **{k: v for k, v in overrides.items() if v is not None})
    except ValueError as exc:
        raise InputError(f"train-encoder: {exc}") from None
    ts = build_training_set(clips, chars, Path(args.cache) if args.cache else out / "cache", set_config,
                            workers=args.jobs)
    print(f"training set: {ts.positions.shape[0]} views of {len(ts.identities)} identities on "
          f"{len(ts.characters)} characters ({ts.manifest_hash[:12]})")
    result = train_encoder(ts, out, encoder, train, resume=not args.no_resume)
    model, meta = load_encoder(out / "encoder")
    stats = heldout_statistics(model, ts, "test")
    result["heldout"] = stats
    print(json.dumps({"best": result["best"], "initial_val_loss": result["initial_val_loss"], "heldout": stats}))
    print(statistics_table(stats))
    atomic_write_text(out / "heldout.json", json.dumps(result, indent=2))
    atomic_write_text(out / "encoder.json", json.dumps({**meta, "heldout": stats}, indent=2))
    if args.install:
        install_checkpoint(out / "encoder", shipped_encoder_path())
    return 0


def refine_learned(pair, initial, options):
    """``--refine learned`` (``learned.field.refine``; imported when used)."""
    from learned.field.refine import refine_learned as refine

    return refine(pair, initial, options, options.field)


def refine_learned_direct(pair, initial, options):
    """``--refine learned+direct``: the field's steps, then direct ones (``learned.field.refine``)."""
    from learned.field.refine import refine_learned as refine

    return refine(pair, initial, options, options.field, with_direct=True)


def default_semantic_model():
    """The packaged encoder (loaded once)."""
    from learned.semantic import shipped_semantic_model

    return shipped_semantic_model()


def register(registry: Registry) -> None:
    """Entry point of the ``refm.plugins`` group."""
    from learned.field.command import configure_train_field, run_train_field

    registry.commands["train-encoder"] = ("train the semantic encoder on the shared data", configure_train, run_train)
    registry.commands["train-field"] = ("build the refinement field's samples and train it", configure_train_field,
                                        run_train_field)
    registry.refiners["learned"] = refine_learned
    registry.refiners["learned+direct"] = refine_learned_direct
    from learned.shipped import shipped_encoder_path, shipped_field_path

    weights = shipped_encoder_path()
    file = weights.with_name(weights.name + ".safetensors")
    if file.is_file():
        registry.semantic_model = default_semantic_model
        registry.versions["semantic_encoder"] = file_digest(file)
    field = shipped_field_path()
    field_file = field.with_name(field.name + ".safetensors")
    if field_file.is_file():  # the refiners' field (batch items of the learned methods depend on it)
        registry.versions["refinement_field"] = file_digest(field_file)
    registry.versions["learned_code"] = source_digest(Path(__file__).parent)
