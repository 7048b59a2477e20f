"""The retargeting pipeline: files in, files and a report out.

``source file --io--> Motion --mapping--> canonical --canonicalise--> init
--refine--> de-canonicalise --io--> BVH / GLB``. Later stages plug in by
name (``INITIALISERS``, ``REFINERS``).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from refm_opt.canonical import topology
from refm_opt.config import SCHEMA_VERSION, RetargetConfig
from refm_opt.facing import canonicalise, decanonicalise
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_all, atomic_write_bytes
from refm_opt.io.bvh import bvh_bytes
from refm_opt.io.fbx_write import fbx_bytes
from refm_opt.io.gltf_write import glb_bytes
from refm_opt.io.loaders import LoadedClip, LoadedTarget, load_clip, load_target
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.reference_pose import DEFAULT_ALIGNMENT
from refm_opt.plugins import ReportContext, registry
from refm_opt.resample import parse_frame_range, resample
from refm_opt.refine_direct import refine_direct
from refm_opt.retarget.copy_init import copy_retarget
from refm_opt.rig import Rig, RigPair, prepare_pair
from refm_opt.retarget.ik_init import ik_retarget
from refm_opt.skeleton import Motion, check_fps
from refm_opt.stages import StageRegistry

log = logging.getLogger(__name__)
OUTPUT_SUFFIXES = (".bvh", ".glb", ".fbx")

# (pair, canonical source motion, options) -> motion on the target skeleton
INITIALISERS: StageRegistry[Callable[[RigPair, Motion, "RetargetOptions"], Motion]] = StageRegistry("--init")
# (pair, initial target motion, options) -> (refined motion, report dict)
REFINERS: StageRegistry[Callable[[RigPair, Motion, "RetargetOptions"], tuple[Motion, dict]]] = StageRegistry(
    "--refine", lambda: registry().refiners)


@dataclass
class RetargetOptions:
    """What ``retarget_files`` does; defaults match the CLI's."""

    init: str = "copy"
    refine: str = "none"
    fps: float | None = None
    frames: str | None = None
    source_map: str | Path | None = None
    target_map: str | Path | None = None
    source_units: str | float = "auto"
    target_units: str | float = "auto"
    source_base: str = "auto"
    target_base: str = "auto"
    align: str = DEFAULT_ALIGNMENT  # how the reference poses are made (``reference_pose.ALIGNMENTS``)
    animation: int | str = 0
    source_bvh_positions: str = "auto"
    target_bvh_positions: str = "auto"
    config: RetargetConfig = RetargetConfig()  # every setting of the methods (``refm_opt.config``)
    field: str | Path | None = None  # --refine learned: a trained field (with or without suffix); None: the packaged one

    @property
    def mask(self) -> str:
        """The editable joints of a refinement (``config.refine.mask``)."""
        return self.config.refine.mask


@INITIALISERS.register("copy")
def _copy(pair: RigPair, source: Motion, options: RetargetOptions) -> Motion:
    return copy_retarget(pair, source)


@INITIALISERS.register("ik")
def _ik(pair: RigPair, source: Motion, options: RetargetOptions) -> Motion:
    return ik_retarget(pair, source, options.config.init.ik)


@REFINERS.register("none")
def _no_refinement(pair: RigPair, initial: Motion, options: RetargetOptions) -> tuple[Motion, dict]:
    return initial, {}


@REFINERS.register("direct")
def _direct(pair: RigPair, initial: Motion, options: RetargetOptions) -> tuple[Motion, dict]:
    return refine_direct(pair, initial, options.config.refine)


@dataclass(frozen=True)
class RetargetResult:
    """The retargeted motion with its pair of rigs and the report written beside it."""

    motion: Motion
    pair: RigPair
    target: LoadedTarget
    report: dict


def mapping_report(pair: RigPair) -> dict:
    """``mapped`` (canonical -> [source joint, target joint]), ``missing`` (canonical -> which rig lacks it), ``extra``."""
    names = topology().names
    s, t = pair.source.mapping, pair.target.mapping
    mapped, missing = {}, {}
    for c, name in enumerate(names):
        js, jt = s.to_rig[c], t.to_rig[c]
        if js >= 0 and jt >= 0:
            mapped[name] = [s.rig_names[js], t.rig_names[jt]]
        else:
            missing[name] = [side for side, j in (("source", js), ("target", jt)) if j < 0]
    return {
        "source_scheme": s.scheme,
        "target_scheme": t.scheme,
        "mapped": mapped,
        "missing": missing,
        "extra": {"source": s.extra, "target": t.extra},
    }


def _check_paths(source: Path, target: Path, output: Path, report: Path | None = None) -> None:
    if output.suffix.lower() not in OUTPUT_SUFFIXES:
        raise InputError(f"output must end in {' or '.join(OUTPUT_SUFFIXES)}", output)
    outputs = [output] + ([report] if report is not None else [])
    for out in outputs:
        for p in (source, target):
            if p.exists() and out.resolve() == p.resolve():
                raise InputError("the output would overwrite an input file", out)
    if report is not None and report.resolve() == output.resolve():
        raise InputError("the report and the motion output are the same file", report)


def prepare_source(clip: LoadedClip, options: RetargetOptions) -> Motion:
    """The source motion cropped to ``options.frames`` and resampled to ``options.fps``."""
    motion = clip.motion
    if options.frames:
        try:
            a, b = parse_frame_range(options.frames, motion.num_frames)
        except ValueError as exc:
            raise InputError(str(exc), clip.path, "--frames") from None
        motion = motion.frames(a, b)
    if options.fps is not None:
        motion = resample(motion, check_fps(options.fps, clip.path, "--fps"))
    return motion


def _log_preparation(clip: LoadedClip, target: LoadedTarget, motion: Motion, pair: RigPair, seconds: float) -> None:
    """``-v``: what was read and chosen before the initialisation (mapping, position convention, reference pose)."""
    for side, loaded, rig, ref in (("source", clip, pair.source, pair.source_ref),
                                   ("target", target, pair.target, pair.target_ref)):
        m = rig.mapping
        log.info("%s %s: %d joints, mapping %s (%d canonical joints mapped, %d missing, %d extra), reference pose "
                 "from %s, hips %.3f m above the feet", side, loaded.path, rig.skeleton.num_joints, m.scheme,
                 int((m.to_rig >= 0).sum()), len(m.missing), len(m.extra), ref.base, ref.hips_height)
        if loaded.bvh_positions is not None:
            log.info("%s BVH positions: %s", side, loaded.bvh_positions.reason)
    log.info("source clip: %d frames at %g fps; prepared in %.2f s", motion.num_frames, motion.fps, seconds)


def retarget(clip: LoadedClip, target: LoadedTarget, options: RetargetOptions, with_metrics: bool = False,
             metrics: str = "all") -> RetargetResult:
    """Retarget a loaded clip onto a loaded target; the report carries timings and the mapping.

    ``with_metrics`` runs the installed report hooks (``refm_opt.plugins``), e.g. the evaluation
    package's ``metrics.init`` and ``metrics.final``; ``metrics`` tells them how much: ``all``, or ``fast``
    (no mesh metrics).
    """
    t0 = time.perf_counter()
    initialise, refine = INITIALISERS[options.init], REFINERS[options.refine]  # unknown names: InputError
    motion = prepare_source(clip, options)
    source = Rig(clip.skeleton, map_rig(clip.skeleton, options.source_map, clip.path), None, motion, str(clip.path))
    tgt_rig = Rig(target.skeleton, map_rig(target.skeleton, options.target_map, target.path), target.character,
                  target.motion, str(target.path))
    pair = prepare_pair(source, tgt_rig, options.source_base, options.target_base, options.align)
    t_prep = time.perf_counter()
    _log_preparation(clip, target, motion, pair, t_prep - t0)
    canon, yaw = canonicalise(source.skeleton, motion, source.mapping, pair.source_ref.forward_local)
    init_motion = initialise(pair, canon, options)
    if not with_metrics:
        del canon  # only the metrics read the canonical source again (memory on long clips)
    t_init = time.perf_counter()
    log.info("init %s: %d frames, heading %.1f deg, %.2f s", options.init, init_motion.num_frames,
             yaw * 180.0 / 3.141592653589793, t_init - t_prep)
    refined, refine_report = refine(pair, init_motion, options)
    t_refine = time.perf_counter()
    log.info("refine %s: %.2f s", options.refine, t_refine - t_init)
    out = decanonicalise(refined, yaw)
    report = {
        "source": str(clip.path),
        "target": str(target.path),
        "schema_version": SCHEMA_VERSION,
        "init": options.init,
        "refine": options.refine,
        "config": options.config.report(),
        "frames": out.num_frames,
        "fps": out.fps,
        "heading_deg": float(yaw * 180.0 / 3.141592653589793),
        "reference_pose": {"source": pair.source_ref.base, "target": pair.target_ref.base, "align": options.align,
                           "aligned": {"source": pair.source_ref.align, "target": pair.target_ref.align}},
        "timings_s": {"prepare": t_prep - t0, "init": t_init - t_prep, "refine": t_refine - t_init},
        "mapping": mapping_report(pair),
        "bvh_positions": {side: None if loaded.bvh_positions is None else loaded.bvh_positions.report()
                          for side, loaded in (("source", clip), ("target", target))},
    }
    report.update(refine_report)
    if with_metrics:
        t_metrics = time.perf_counter()
        context = ReportContext(pair, canon, init_motion, refined, metrics)
        for hook in registry().report_hooks:
            report.update(hook(context))
        report["timings_s"]["metrics"] = time.perf_counter() - t_metrics
    return RetargetResult(out, pair, target, report)


def motion_file_bytes(path: str | Path, target: LoadedTarget, motion: Motion) -> bytes:
    """The content of the output file ``path`` for ``motion`` on ``target``: BVH (its skeleton), GLB or FBX
    (its character) by extension.

    A BVH target keeps its channel layout, unit and position convention; other BVH outputs are in metres,
    absolute positions (see ``refm_opt.io.bvh``). FBX goes through Blender (``refm_opt.io.fbx_write``).
    """
    path = Path(path)
    if path.suffix.lower() == ".bvh":
        channels = target.bvh_channels
        units = target.unit if target.bvh_channels is not None else "m"
        positions = "absolute" if target.bvh_positions is None else target.bvh_positions.convention
        return bvh_bytes(target.skeleton, motion, channels, units, positions)
    if path.suffix.lower() == ".fbx":
        return fbx_bytes(target.skeleton, target.character, motion)
    return glb_bytes(target.skeleton, target.character, motion)


def write_motion(path: str | Path, result: RetargetResult) -> None:
    """Write the retargeted motion atomically (see ``motion_file_bytes``)."""
    atomic_write_bytes(path, motion_file_bytes(path, result.target, result.motion))


def retarget_files(
    source: str | Path, target: str | Path, output: str | Path, options: RetargetOptions | None = None,
    report_path: str | Path | None = None, report_metrics: str = "all",
) -> dict:
    """Read, retarget, write the output and optionally a JSON report, all or nothing; returns the report.

    ``report_metrics``: the report's metrics, ``all`` or ``fast`` (no mesh metrics; see ``retarget``).
    """
    options = options or RetargetOptions()
    t0 = time.perf_counter()
    source, target, output = Path(source), Path(target), Path(output)
    _check_paths(source, target, output, None if report_path is None else Path(report_path))
    clip = load_clip(source, options.source_units, options.animation, bvh_positions=options.source_bvh_positions)
    tgt = load_target(target, options.target_units, options.target_bvh_positions)
    result = retarget(clip, tgt, options, with_metrics=report_path is not None, metrics=report_metrics)
    motion, report = result.motion, dict(result.report)
    del clip, result  # the source frames and the rig pair go before the output is formatted (long clips)
    files = {output: motion_file_bytes(output, tgt, motion)}
    report["output"] = str(output)
    report["wall_time_s"] = time.perf_counter() - t0
    if report_path is not None:
        files[Path(report_path)] = json.dumps(report, indent=2).encode("utf-8")
    atomic_write_all(files)
    return report
