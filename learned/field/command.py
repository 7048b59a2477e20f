"""``refm train-field``: build the field's samples and train it (registered by ``learned.plugin``).

Pairs: every training clip of the shared data (the encoder's clip split: ``training_set.clip_splits``)
x ``BODIES_PER_CLIP`` (12) of the ``--bodies`` training characters with meshes (the 8 MPFB2 presets and
random mixes, ``character_pool.character_pool``), taken in turn so that every character gets a share of
the clips, x both initialisations (``--pairs N``: N of them, spread over the list); held out: the
encoder's test clips x the characters the encoder never saw (the Quaternius ones, ``presets=False``).
``--windows`` windows per pair (``samples.SampleConfig``); ``--target`` the direction imitated
(``samples``: the solver's own, the raw gradient, or the flow toward a capped converged solve).
``--quick`` uses the embedded demo clip and character (a few windows, a tiny field): the command's path
end to end in well under a minute. Under ``torchrun`` (e.g. ``torchrun --nproc-per-node 2 -m refm_opt.cli train-field -o DIR``)
the processes join one group: rank 0 builds the samples, every rank trains on its share of the batches
(``train``). The samples are cached (``--cache``, default ``OUTPUT/samples``) and training resumes from ``OUTPUT/resume.pt``;
``--install`` copies the trained field over the packaged one (``learned.shipped.shipped_field_path``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.loaders import LoadedTarget, load_target

QUICK_FIELD = dict(blocks=1, hidden=32, heads=2, mlp=64)
QUICK_FLOW = dict(flow_descent=2, flow_lbfgs=3)  # --quick --target flow: a token capped solve
BODIES_PER_CLIP = 12  # training characters per (training clip, initialisation)
PRESET_COUNT = 8  # the MPFB2 presets, the first training characters


def configure_train_field(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, help="output folder (field, resume state, summary)")
    p.add_argument("--data", help="shared data folder (default: $REFM_DATA or ../shared/data)")
    p.add_argument("--cache", help="sample cache folder (default: OUTPUT/samples)")
    p.add_argument("--target", default="gradient", choices=("gradient", "raw", "flow"),
                   help="the direction imitated: the direct solver's own (default), the raw projected gradient, or "
                        "the flow toward a capped converged solve (learned.field.samples)")
    p.add_argument("--pairs", type=int, help="train on this many of the training pairs, spread over them (default "
                                             "all; flow samples cost a capped converged solve each)")
    p.add_argument("--config", default="small", choices=("small", "report"), help="the field's size")
    p.add_argument("--epochs", type=int, help="override the number of epochs")
    p.add_argument("--windows", type=int, default=1, help="windows drawn per (clip, character, init)")
    p.add_argument("--bodies", type=int, default=BODIES_PER_CLIP,
                   help=f"training characters: the {PRESET_COUNT} MPFB2 presets and random mixes; each training clip "
                        f"gets {BODIES_PER_CLIP} of them in turn (at least {BODIES_PER_CLIP})")
    p.add_argument("--jobs", type=int, default=2, help="processes building the samples")
    p.add_argument("--quick", action="store_true", help="tiny run on the embedded demo data (tests)")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if OUTPUT/resume.pt exists")
    p.add_argument("--install", action="store_true", help="copy the trained field over the packaged one")


def field_pairs(args: argparse.Namespace):
    """(train pairs, held-out pairs, characters by path)."""
    from learned.field.samples import SamplePair

    if args.quick:
        from refm_opt.cli import demo_files

        clip, character = (str(p) for p in demo_files())
        chars = {character: load_target(character)}
        pairs = [SamplePair(clip, character, init, seed) for init in ("copy", "ik") for seed in range(3)]
        return pairs[1:3] + pairs[4:], [pairs[0], pairs[3]], chars
    from learned.character_pool import character_pool
    from learned.training_set import clip_splits
    from refm_opt.data_paths import shared_clips, shared_data, spread

    if args.pairs is not None and args.pairs < 1:
        raise InputError(f"--pairs must be at least 1, got {args.pairs}")
    if args.bodies < BODIES_PER_CLIP:
        raise InputError(f"--bodies must be at least {BODIES_PER_CLIP}, got {args.bodies}")
    data = shared_data(args.data)
    splits = clip_splits(shared_clips(data))
    train_chars = _by_path(character_pool(data, args.bodies - PRESET_COUNT, 0, shipped=False))
    heldout_chars = _by_path(character_pool(data, 0, presets=False))
    train_clips = sorted(c for c in splits if splits[c] == "train")
    test_clips = sorted(c for c in splits if splits[c] == "test")
    return (spread(_clip_pairs(train_clips, list(train_chars), BODIES_PER_CLIP), args.pairs),
            _clip_pairs(test_clips, list(heldout_chars), len(heldout_chars)), {**train_chars, **heldout_chars})


def _clip_pairs(clips: list, characters: list[str], per_clip: int) -> list:
    """Pairs of every clip with ``per_clip`` of ``characters``, taken in turn from where the last clip's ended
    (every character when ``per_clip`` is their number), x both initialisations; seeds numbered in order."""
    from learned.field.samples import SamplePair

    chosen = ((clip, characters[(k * per_clip + i) % len(characters)]) for k, clip in enumerate(clips)
              for i in range(per_clip))
    return [SamplePair(str(clip), name, init, seed=k)
            for k, (clip, name, init) in enumerate((c, n, i) for c, n in chosen for i in ("copy", "ik"))]


def _by_path(targets: dict[str, LoadedTarget]) -> dict[str, LoadedTarget]:
    return {str(t.path): t for t in targets.values()}


_POOL: dict = {}


def _build_part(part: list) -> list:
    """Worker side: one target's pairs (the characters come with the fork)."""
    from learned.field.samples import build_samples

    return build_samples(part, _POOL["chars"], _POOL["cache"], _POOL["config"], _POOL["direct"], _POOL["encoder"],
                         progress=False)


def build_all(pairs: list, chars: dict, cache: Path, config, encoder: str | None, jobs: int, direct=None) -> list[Path]:
    """The sample files of ``pairs``, built by ``jobs`` forked processes (pairs grouped by target), imitating
    ``direct`` (a ``DirectConfig``; default the default one)."""
    from learned.field.samples import build_samples, check_manifest, manifest_for
    from refm_opt.progress import progress_bar
    from refm_opt.refine_direct import DirectConfig

    direct = direct or DirectConfig()
    if jobs <= 1 or len(pairs) < 8:
        return build_samples(pairs, chars, cache, config, direct, encoder)
    check_manifest(cache, manifest_for(config, direct, encoder))
    by_target: dict[str, list] = {}
    for pair in pairs:
        by_target.setdefault(pair.target, []).append(pair)
    parts = [group[a:a + 16] for group in by_target.values() for a in range(0, len(group), 16)]
    _POOL.update(chars=chars, cache=cache, config=config, direct=direct, encoder=encoder)
    files = []
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
        bar = progress_bar(total=len(pairs), desc="field samples", unit="pair")
        for part, done in zip(parts, pool.map(_build_part, parts)):
            files.extend(done)
            bar.update(len(part))
        bar.close()
    return files


def _distributed() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized()


def _join_torchrun() -> int:
    """Under ``torchrun`` (``WORLD_SIZE`` > 1): join the process group (NCCL on GPUs, else gloo); this rank."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return 0
    import torch
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        if torch.cuda.is_available():
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    return dist.get_rank()


def run_train_field(args: argparse.Namespace) -> int:
    from learned.field.model import CONFIGS, FieldConfig
    from learned.field.samples import SampleConfig
    from learned.field.train import FieldTrainConfig, load_samples, train_field
    from learned.checkpoint import install_checkpoint
    from learned.shipped import shipped_field_path
    from refm_opt.io.atomic import atomic_write_text
    from refm_opt.plugins import registry

    out = Path(args.output)
    train_pairs, heldout_pairs, chars = field_pairs(args)
    sample_config = SampleConfig(target=args.target, window_frames=32 if args.quick else 64, windows=args.windows,
                                 **(QUICK_FLOW if args.quick else {}))
    field_config = FieldConfig(**QUICK_FIELD) if args.quick else CONFIGS[args.config]
    train_config = FieldTrainConfig(epochs=3, batch=4) if args.quick else FieldTrainConfig()
    if args.epochs is not None:
        train_config = replace(train_config, epochs=args.epochs)
    encoder = registry().versions.get("semantic_encoder")
    cache = Path(args.cache) if args.cache else out / "samples"
    rank = _join_torchrun()
    if rank != 0:  # rank 0 builds the samples; the others read them once they are there
        import torch.distributed as dist

        dist.barrier()
    train_files = build_all(train_pairs, chars, cache, sample_config, encoder, args.jobs)
    heldout_files = build_all(heldout_pairs, chars, cache, sample_config, encoder, args.jobs)
    if rank == 0 and _distributed():
        import torch.distributed as dist

        dist.barrier()
    train, heldout = load_samples(train_files), load_samples(heldout_files) if heldout_files else None
    if rank == 0:
        print(f"samples: {len(train)} training states of {len(train_files)} pairs, "
              f"{0 if heldout is None else len(heldout)} held-out states of {len(heldout_files)} pairs")
    meta = {"samples": {"manifest": json.loads((cache / "manifest.json").read_text()),
                        "train_pairs": len(train_files), "heldout_pairs": len(heldout_files)}}
    summary, _ = train_field(train, heldout, out, field_config, train_config, meta, resume=not args.no_resume)
    if rank != 0:
        return 0
    print(json.dumps({"train": summary["train"], "heldout": summary["heldout"], "seconds": summary["seconds"]}))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    if args.install:
        install_checkpoint(out / "field", shipped_field_path())
    return 0
