"""The evaluation package's extensions of ``refm``: the ``eval`` command and report metrics."""

from __future__ import annotations

import argparse
import json
import weakref
from pathlib import Path

import numpy as np

from refm_opt.plugins import Registry, ReportContext
from refm_opt.digests import source_digest


_EVALUATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # character -> MotionEvaluator


def _evaluator(character, mapping):
    """The metric evaluator of ``character`` with ``mapping``, built once per character object and mapping
    (a batch's items on one target reuse it)."""
    from evaluation.metrics import MotionEvaluator

    known = _EVALUATORS.get(character)
    if known is None or not np.array_equal(known.mapping.to_rig, mapping.to_rig):
        known = _EVALUATORS[character] = MotionEvaluator(character, mapping)
    return known


def report_metrics(ctx: ReportContext) -> dict:
    """``metrics.init`` and ``metrics.final`` of a retargeting (target must have a mesh), and the seconds the
    Pen metric took of them (``metrics_timings_s.pen``); ``ctx.metrics == "fast"`` leaves out the mesh
    metrics (the Pen family)."""
    target = ctx.pair.target
    if target.character is None:
        return {"metrics": None}
    evaluator = _evaluator(target.character, target.mapping)
    source = (ctx.pair.source.skeleton, ctx.pair.source.mapping, ctx.source_motion)
    mesh = ctx.metrics != "fast"
    pen_s0 = evaluator.pen_seconds
    init = evaluator.evaluate(ctx.init_motion, source, mesh=mesh)
    final = init if ctx.final_motion is ctx.init_motion else evaluator.evaluate(ctx.final_motion, source, mesh=mesh)
    return {"metrics": {"init": init, "final": dict(final)}, "metrics_timings_s": {"pen": evaluator.pen_seconds - pen_s0}}


def batch_summary(rows: list[dict]) -> str:
    """``refm batch``'s summary section: means with intervals over characters (``evaluation.batch_summary``)."""
    from evaluation.batch_summary import batch_summary as summary

    return summary(rows)


def configure_eval(p: argparse.ArgumentParser) -> None:
    from refm_opt.cli import add_bvh_positions_option

    p.add_argument("motion", help="motion on the target's skeleton (.bvh, .glb, .gltf)")
    p.add_argument("--target", required=True, help="the skinned target character (.glb/.gltf)")
    p.add_argument("--source", help="the source clip, with the motion's frames (for Sem_sim and foot skating)")
    p.add_argument("--gt", help="ground-truth motion on the target (for MSE)")
    p.add_argument("--units", default="auto", help="BVH length unit of MOTION and GT")
    add_bvh_positions_option(p, "--bvh-positions", "BVH MOTION and GT")
    p.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")


def run_eval(args: argparse.Namespace) -> int:
    from evaluation.metrics import MotionEvaluator
    from refm_opt.errors import InputError
    from refm_opt.io.atomic import atomic_write_text
    from refm_opt.io.loaders import load_clip, load_target
    from refm_opt.mapping.rig_mapping import map_rig
    from refm_opt.joints_by_name import motion_for_skeleton

    target = load_target(args.target)
    if target.character is None:
        raise InputError("refm eval needs a skinned character as --target", args.target)
    clip = load_clip(args.motion, args.units, bvh_positions=args.bvh_positions)
    motion = motion_for_skeleton(clip.motion, clip.skeleton, target.skeleton, args.motion)
    evaluator = MotionEvaluator(target.character, map_rig(target.skeleton, None, args.target))
    gt = None
    if args.gt:
        g = load_clip(args.gt, args.units, bvh_positions=args.bvh_positions)
        if g.motion.num_frames != motion.num_frames:
            raise InputError(f"ground truth has {g.motion.num_frames} frames, the motion {motion.num_frames}", args.gt)
        gt = (g.skeleton, map_rig(g.skeleton, None, args.gt), g.motion)
    source = None
    if args.source:
        s = load_clip(args.source)
        if s.motion.num_frames != motion.num_frames:
            raise InputError(f"Sem_sim needs the source with the motion's frames: the source has {s.motion.num_frames}, "
                             f"the motion {motion.num_frames} (retarget with the same --frames/--fps)", args.source)
        source = (s.skeleton, map_rig(s.skeleton, None, args.source), s.motion)
    metrics = evaluator.evaluate(motion, source, gt)
    result = {"motion": str(args.motion), "target": str(args.target), **metrics}
    for key, value in result.items():
        shown = "null" if value is None else (f"{value:.4f}" if isinstance(value, float) else value)
        print(f"{key:16s} {shown}")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=2))
    return 0


def register(registry: Registry) -> None:
    """Entry point of the ``refm.plugins`` group."""
    from evaluation.view.browser_setup import configure_setup_browser, run_setup_browser
    from evaluation.view.command import configure_study, configure_view, run_study, run_view

    registry.commands["eval"] = ("print the metrics of a motion on a target character", configure_eval, run_eval)
    registry.commands["view"] = ("write a browser page that plays a source and its results side by side",
                                 configure_view, run_view)
    registry.commands["study"] = ("write a blind-ranking page of results (or summarise its ratings)",
                                  configure_study, run_study)
    registry.commands["setup-browser"] = ("install Chromium and chromedriver for the viewer's browser tests",
                                          configure_setup_browser, run_setup_browser)
    registry.report_hooks.append(report_metrics)
    registry.versions["evaluation_code"] = source_digest(Path(__file__).parent)  # the report metrics' code
    registry.summaries.append(batch_summary)
