"""Benchmark: the copy's alignments (``--align``) on rigs whose rests differ, and the rule that picks the default.

Sources are clips on rigs with standing rests, as production motion comes
(a Mixamo clip on its character's rig): ``--clips`` shared clips at
``--fps`` (their first ``--frames`` frames), copied once (``swing``) onto
each ``--source-rigs`` rig, then taken as the source from that rig's own
rest. (Most shared BVH skeletons have a zero pose that is not a standing
pose, where every alignment is the swing.) Targets: the ``--presets`` as
generated (bound with the arms about 48 degrees down) and as their rig
variants (``evaluation.rig_variants``: a T-pose, arms 10 and 20 degrees
below and 10 above horizontal, an A-pose at 45 degrees, rotated bone-local
frames), and the Quaternius characters. Every source x target
is copied with each alignment and measured: limb Pen, strict Pen, Sem_sim,
and the limb direction error (mean angle in degrees between each arm and
leg bone of the target and the same bone of the source, both in world
space, where the copy keeps the source's heading: the source's T-pose frame
and the target's agree). A target that is the source rig itself is skipped.

The rule, fixed before measuring: the default is the alignment with the
lowest mean strict Pen among those whose mean Sem_sim is within
``SEM_MARGIN`` (0.005) of the best; strict Pen within 1% of each other is
a tie, and a tie goes to the one listed first in ``ALIGNMENTS``. Prints
one JSON line per copy, the table per alignment (all targets, and per
target kind), and the pick.

    python -m evaluation.bench_align [--data DIR] [--clips 4] [--fps 30] [--frames 120]
        [--presets average,heavy] [--source-rigs "average,average t-pose,average arms-10,Superhero_Male_FullBody"]
        [--alignments swing,rest,matched] [-o rows.jsonl]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
from pathlib import Path

import numpy as np
from tqdm import tqdm

from refm_opt.data_paths import ensure_character_files, shared_clips, shared_data, spread
from refm_opt.io.loaders import LoadedClip, LoadedTarget, load_clip, load_target
from refm_opt.kinematics import motion_world
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.reference_pose import ALIGNMENTS
from refm_opt.canonical import SIDES

from evaluation.dataset import retarget_pair
from evaluation.metrics import MotionEvaluator
from evaluation.rig_variants import rig_variants
from evaluation.script import run_script

SEM_MARGIN = 0.005
LIMB_BONES = tuple((f"{s}{a}", f"{s}{b}") for s in SIDES
                   for a, b in (("Arm", "ForeArm"), ("ForeArm", "Hand"), ("UpLeg", "Leg"), ("Leg", "Foot")))


def limb_direction_error(source, target) -> float:
    """Mean angle (degrees) between the arm and leg bones of two posed rigs, each (skeleton, mapping, motion)."""
    def directions(sk, mapping, motion):
        pos, _ = motion_world(sk, motion)
        d = np.stack([pos[:, mapping.rig_index(b)] - pos[:, mapping.rig_index(a)] for a, b in LIMB_BONES], axis=1)
        return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)

    cos = np.sum(directions(*source) * directions(*target), axis=-1)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).mean())


def pick(rows: list[dict], alignments: list[str]) -> tuple[str, dict]:
    """The rule's choice over ``rows`` (module notes) and the means it compared."""
    means = {a: {k: statistics.mean(r[k] for r in rows if r["align"] == a) for k in ("pen_strict", "sem_sim")}
             for a in alignments}
    best_sem = max(m["sem_sim"] for m in means.values())
    eligible = [a for a in alignments if means[a]["sem_sim"] >= best_sem - SEM_MARGIN]
    lowest = min(means[a]["pen_strict"] for a in eligible)
    return next(a for a in eligible if means[a]["pen_strict"] <= 1.01 * lowest), means


def _targets(data: Path, folder: Path, presets: list[str]) -> list[tuple[str, str, LoadedTarget]]:
    """(kind, name, target) for every preset, its variants, and the Quaternius characters."""
    files = ensure_character_files(data, folder)
    out = []
    for name, path in files.items():
        loaded = load_target(path)
        if name in presets:
            out.append(("preset", name, loaded))
            mapping = map_rig(loaded.skeleton)
            for variant, character in rig_variants(loaded.character, mapping).items():
                out.append((variant, f"{name} {variant}", LoadedTarget(path, character.skeleton, character)))
        elif path.suffix == ".gltf":
            out.append(("quaternius", name, loaded))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--presets", default="average,heavy")
    ap.add_argument("--source-rigs", default="average,average t-pose,average arms-10,Superhero_Male_FullBody",
                    help="comma-separated target names (as in the table) whose rigs carry the sources")
    ap.add_argument("--alignments", default=",".join(ALIGNMENTS))
    ap.add_argument("-o", "--output", help="JSON lines file (default: print only)")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    alignments = args.alignments.split(",")
    unknown = [a for a in alignments if a not in ALIGNMENTS]
    if unknown:
        raise SystemExit(f"unknown alignments {unknown}; known: {', '.join(ALIGNMENTS)}")
    out_dir = Path(args.output).parent if args.output else Path(".")
    targets = _targets(data, out_dir / "characters", args.presets.split(","))
    by_name = {name: target for _, name, target in targets}
    rigs = args.source_rigs.split(",")
    missing = [r for r in rigs if r not in by_name]
    if missing:
        raise SystemExit(f"unknown source rigs {missing}; known: {', '.join(by_name)}")
    clips = spread(shared_clips(data), args.clips)
    sources = []  # (source rig name, clip name, LoadedClip on that rig)
    for clip_path in clips:
        clip = load_clip(clip_path)
        for rig in rigs:
            authored = retarget_pair(clip, by_name[rig], "copy/swing", args.fps, args.frames)
            sources.append((rig, clip_path.name, LoadedClip(clip_path, by_name[rig].skeleton, authored.motion)))
    rows = []
    evaluators: dict[str, MotionEvaluator] = {}
    total = sum(name != rig for rig, _, _ in sources for _, name, _ in targets) * len(alignments)
    with tqdm(total=total, desc="copies", unit="copy") as bar:
        for rig, clip_name, source_clip in sources:
            for kind, name, target in targets:
                if name == rig:
                    continue
                measured: dict[bytes, dict] = {}
                for align in alignments:
                    result = retarget(source_clip, target, RetargetOptions(align=align))
                    tgt, src = result.pair.target, result.pair.source
                    if name not in evaluators:
                        evaluators[name] = MotionEvaluator(target.character, tgt.mapping)
                    source = (src.skeleton, src.mapping, src.motion)
                    key = hashlib.sha256(result.motion.rotations.tobytes() + result.motion.root_translation.tobytes())
                    if key.digest() not in measured:  # alignments that copy the same bits are measured once
                        measured[key.digest()] = evaluators[name].evaluate(result.motion, source)
                    metrics = measured[key.digest()]
                    row = {"clip": clip_name, "source_rig": rig, "target": name, "kind": kind, "align": align,
                           "aligned": result.pair.target_ref.align, "frames": result.motion.num_frames,
                           "direction_error_deg": limb_direction_error(source, (tgt.skeleton, tgt.mapping, result.motion)),
                           **{k: metrics[k] for k in ("pen_limb", "pen_strict", "pen", "sem_sim", "curv")}}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    bar.update(1)
    if args.output:
        Path(args.output).write_text("".join(json.dumps(r) + "\n" for r in rows))
    _table(rows, alignments)


def _table(rows: list[dict], alignments: list[str]) -> None:
    kinds = ["all"] + sorted({r["kind"] for r in rows})
    print(f"\n{'targets':16s} {'align':7s} {'n':>4s} {'limb Pen':>9s} {'strict':>8s} {'Pen':>7s} {'Sem_sim':>8s} "
          f"{'dir err deg':>11s}")
    for kind in kinds:
        for a in alignments:
            sel = [r for r in rows if r["align"] == a and kind in ("all", r["kind"])]
            if not sel:
                continue
            mean = lambda k, sel=sel: statistics.mean(r[k] for r in sel)  # noqa: E731
            print(f"{kind:16s} {a:7s} {len(sel):4d} {mean('pen_limb'):9.4f} {mean('pen_strict'):8.4f} {mean('pen'):7.4f} "
                  f"{mean('sem_sim'):8.4f} {mean('direction_error_deg'):11.2f}")
    choice, means = pick(rows, alignments)
    print(json.dumps({"pick": choice, "rule": f"lowest strict Pen within {SEM_MARGIN} of the best Sem_sim", "means": means}))
    print(f"rule: lowest mean strict Pen among alignments within {SEM_MARGIN} of the best mean Sem_sim "
          f"(1% ties to the first listed) -> {choice}")


if __name__ == "__main__":
    run_script(main)
