"""The report's ablation table for the refinement field, in one command.

Each variant builds its own samples (its energy and inputs), trains the small field on them and refines
held-out pairs through ``--refine learned`` with its own energy:

- ``full``: the shipped recipe (gradient target, the default E_sem weight 1.0, canonical inputs, S = 4 and K = 4);
- ``no_canonicaliser``: the field's motion features left in the world's axes, not turned to the window's
  first heading (``FieldConfig.canonical``), samples rebuilt and field retrained;
- ``no_semantic``: no E_sem in the energy the samples imitate and the refinement minimises, and no
  semantic conditioning (the field's source embedding is zero);
- ``one_step``: no progressive refinement: one state per window (S = 1) and one refinement step (K = 1),
  the same backbone and energy;
- ``sem_0.1``, ``sem_0.2``, ``sem_0.5``: E_sem's weight lambda_sem (the report's grid; 1.0 in ``full``),
  targets rebuilt.

Training set: ``--pairs`` of ``refm train-field``'s training pairs, spread over them (a reduced set);
cosine on its held-out pairs (the encoder's test clips x the Quaternius characters). Refinement pairs:
``--eval-pairs`` of the test clips x characters no variant trained on (4 MPFB2 mixes beyond the training
ones and the Quaternius characters), their first ``--max-frames`` frames, IK-initialised once; the rows
``ik`` and ``direct`` (K = 4, the default energy) are the references. Per variant: samples, training and
refinement time, train and held-out cosine, and the medians of limb Pen, strict Pen, Curv, Sem_sim and foot
skate over the pairs. Each variant's folder under ``-o`` keeps its samples and training state, so a stopped
run resumes. Not run in CI (about 5 minutes per variant with the defaults). Usage::

    python -m evaluation.ablations -o DIR [--data DIR] [--variants full,...] [--pairs 192] [--eval-pairs 8]
        [--epochs 30] [--max-frames 120] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from refm_opt.config import RetargetConfig
from refm_opt.energy.config import EnergyConfig
from refm_opt.errors import InputError
from refm_opt.io.loaders import load_clip
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.pipeline import REFINERS, RetargetOptions, retarget
from refm_opt.refine_direct import DirectConfig

from evaluation.compare_runtime import METRICS
from evaluation.tables import markdown_table
from evaluation.metrics import MotionEvaluator
from evaluation.script import run_script


@dataclass(frozen=True)
class Variant:
    """One row of the table: what it changes against ``full``."""

    sem: float = EnergyConfig().sem  # E_sem's weight (0: no E_sem and no semantic conditioning)
    canonical: bool = True
    states: int = 4  # S, and the refinement's K


VARIANTS = {"full": Variant(), "no_canonicaliser": Variant(canonical=False), "no_semantic": Variant(sem=0.0),
            "one_step": Variant(states=1), "sem_0.1": Variant(sem=0.1), "sem_0.2": Variant(sem=0.2),
            "sem_0.5": Variant(sem=0.5)}
UNSEEN_MIXES = 4  # MPFB2 mixes beyond the training ones, refined on


def _direct(variant: Variant) -> DirectConfig:
    return replace(DirectConfig(), energy=replace(EnergyConfig(), sem=variant.sem))


def _sample_config(variant: Variant):
    from learned.field.samples import SampleConfig

    return SampleConfig(states=variant.states, canonical=variant.canonical)


def build_variant(variant: Variant, train_pairs: list, heldout_pairs: list, chars: dict, folder: Path,
                  jobs: int) -> tuple[list, list, float]:
    """The variant's sample files (training, held out) under ``folder/samples`` and the seconds they took.

    Every variant's samples are built before this process runs torch or OpenMP: a process forked after
    that can hang in the child (``build_all`` forks its workers)."""
    from learned.field.command import build_all
    from refm_opt.plugins import registry

    encoder = registry().versions.get("semantic_encoder")
    t0 = time.perf_counter()
    files = [build_all(pairs, chars, folder / "samples", _sample_config(variant), encoder, jobs, _direct(variant))
             for pairs in (train_pairs, heldout_pairs)]
    return files[0], files[1], time.perf_counter() - t0


def train_variant(variant: Variant, train_files: list, heldout_files: list, folder: Path, epochs: int) -> dict:
    """Train the variant's field under ``folder`` (resumable); its timing and cosines."""
    from learned.field.model import SMALL
    from learned.field.train import FieldTrainConfig, load_samples, train_field

    t0 = time.perf_counter()
    train, heldout = load_samples(train_files), load_samples(heldout_files)
    meta = {"samples": {"manifest": json.loads((folder / "samples" / "manifest.json").read_text()),
                        "train_pairs": len(train_files), "heldout_pairs": len(heldout_files)}}
    field = replace(SMALL, steps=variant.states, canonical=variant.canonical)
    summary, _ = train_field(train, heldout, folder, field, FieldTrainConfig(epochs=epochs), meta)
    return {"train_s": time.perf_counter() - t0, "train_states": len(train), "heldout_states": len(heldout),
            "train_cosine": summary["train"]["cosine"], "heldout_cosine": summary["heldout"]["cosine"]}


def eval_pairs(args, data) -> list:
    """(clip path, target) pairs to refine: test clips x characters no variant trained on, spread."""
    from learned.character_pool import character_pool
    from learned.field.command import BODIES_PER_CLIP, PRESET_COUNT
    from learned.training_set import clip_splits
    from refm_opt.data_paths import shared_clips, spread

    trained = BODIES_PER_CLIP - PRESET_COUNT
    mixes = character_pool(data, trained + UNSEEN_MIXES, 0, presets=False, shipped=False)
    unseen = [t for name, t in mixes.items() if int(name.split("_")[-1]) >= trained]
    unseen += list(character_pool(data, 0, presets=False).values())
    test = [c for c, s in clip_splits(shared_clips(data)).items() if s == "test"]
    return spread([(c, t) for c in test for t in unseen], args.eval_pairs)


def _refined_rows(name: str, refine: str, steps: int, direct: DirectConfig, field: Path | None, cases: list) -> list:
    """One row per case: the solve time and metrics of ``refine`` (``learned`` with ``field``) on its IK start."""
    from learned.field.refine import refine_learned

    rows = []
    config = replace(RetargetConfig(), refine=replace(direct, solver=replace(direct.solver, steps=steps)))
    options = RetargetOptions(init="ik", refine=refine, config=config)
    def run(case: dict):
        if refine == "learned":
            return refine_learned(case["pair"], case["initial"], options, field)
        return REFINERS[refine](case["pair"], case["initial"], options)

    for case in cases:
        run(case)  # builds: Functions, E_pen term, the field
        t0 = time.perf_counter()
        motion, _ = run(case)
        seconds = time.perf_counter() - t0
        metrics = case["evaluator"].evaluate(motion, case["source"])
        rows.append({"variant": name, "pair": case["name"], "solve_s": seconds, **{k: metrics[k] for k in METRICS}})
    return rows


def prepare_cases(pairs: list, max_frames: int) -> list:
    """Each refinement pair's IK start (its first ``max_frames`` frames), evaluator and its ``ik`` row's metrics."""
    cases = []
    for clip_path, target in pairs:
        clip = load_clip(clip_path)
        base = retarget(clip, target, RetargetOptions(init="ik", frames=f"0:{min(max_frames, clip.motion.num_frames)}"))
        evaluator = MotionEvaluator(target.character, map_rig(target.skeleton, None, target.path))
        source = (base.pair.source.skeleton, base.pair.source.mapping, base.pair.source.motion)
        cases.append({"name": f"{Path(clip_path).name}:{Path(str(target.path)).name}", "pair": base.pair,
                      "initial": base.motion, "evaluator": evaluator, "source": source,
                      "ik": evaluator.evaluate(base.motion, source)})
    return cases


def medians(rows: list[dict]) -> dict:
    return {k: float(np.median([r[k] for r in rows if r.get(k) is not None]))
            for k in ("solve_s", *METRICS) if any(r.get(k) is not None for r in rows)}


COLUMNS = ("variant", "train_states", "samples_s", "train_s", "train_cosine", "heldout_cosine", "solve_s", *METRICS)


def main(argv: list[str] | None = None) -> None:
    from learned.field.command import BODIES_PER_CLIP, field_pairs
    from refm_opt.data_paths import shared_data

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True, help="folder of the variants' samples, fields and results")
    ap.add_argument("--data")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"of {', '.join(VARIANTS)}")
    ap.add_argument("--pairs", type=int, default=192, help="training pairs of each variant (spread)")
    ap.add_argument("--eval-pairs", type=int, default=8, help="held-out pairs refined")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--max-frames", type=int, default=120, help="frames refined per pair (from the start)")
    ap.add_argument("--jobs", type=int, default=2, help="processes building the samples")
    args = ap.parse_args(argv)
    names = [v for v in args.variants.split(",") if v]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        raise InputError(f"unknown variant {unknown[0]!r}; known: {', '.join(VARIANTS)}")
    data = shared_data(args.data)
    out = Path(args.output)
    train_pairs, heldout_pairs, chars = field_pairs(argparse.Namespace(quick=False, data=str(data), bodies=BODIES_PER_CLIP,
                                                                       pairs=args.pairs))
    built = {name: build_variant(VARIANTS[name], train_pairs, heldout_pairs, chars, out / name, args.jobs)
             for name in names}
    cases = prepare_cases(eval_pairs(args, data), args.max_frames)
    summary = [{"variant": "ik", **medians([{"solve_s": 0.0, **c["ik"]} for c in cases])}]
    reference = _refined_rows("direct", "direct", 4, DirectConfig(), None, cases)
    summary.append({"variant": "direct", **medians(reference)})
    for row in reference:
        print(json.dumps(row), flush=True)
    for name in names:
        variant, (train_files, heldout_files, seconds) = VARIANTS[name], built[name]
        trained = train_variant(variant, train_files, heldout_files, out / name, args.epochs)
        rows = _refined_rows(name, "learned", variant.states, _direct(variant), out / name / "field", cases)
        for row in rows:
            print(json.dumps(row), flush=True)
        summary.append({"variant": name, "samples_s": seconds, **trained, **medians(rows)})
        print(json.dumps({"summary": summary[-1]}), flush=True)
    print(f"{len(train_pairs)} training pairs, {len(heldout_pairs)} held-out pairs, {len(cases)} refined pairs of "
          f"{args.max_frames} frames")
    print(markdown_table(summary, COLUMNS))


if __name__ == "__main__":
    run_script(main)
