"""The ``refm`` command line: retarget, info, demo, characters.

Bad input ends with ``refm: error: <file>, <place>: <what>`` on standard
error and exit status 2; no output file is left behind.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from importlib import resources
from pathlib import Path

from refm_opt.errors import InputError, NoAnimationError
from refm_opt.io.bvh_positions import POSITION_CONVENTIONS
from refm_opt.progress import progress_bar, set_quiet
from refm_opt.skeleton import MAX_FPS, check_fps

log = logging.getLogger("refm")
EXIT_BAD_INPUT = 2


def _add_retarget_options(p: argparse.ArgumentParser) -> None:
    from refm_opt.pipeline import INITIALISERS, REFINERS
    from refm_opt.refine_direct import DEFAULT_SOLVER, SOLVER_PRESETS, DirectConfig
    from refm_opt.reference_pose import ALIGNMENTS, DEFAULT_ALIGNMENT
    from refm_opt.energy.problem import MASKS
    from refm_opt.solver import SolverConfig

    p.add_argument("--init", default="copy", choices=INITIALISERS.names(), help="initialisation (default copy)")
    p.add_argument("--refine", default="none", choices=REFINERS.names(), help="refinement (default none)")
    p.add_argument("--fps", help=f"output frame rate in (0, {MAX_FPS:g}] (default: the source's)")
    p.add_argument("--frames", metavar="A:B", help="source frames A to B-1 (Python slice)")
    p.add_argument("--map", dest="source_map", metavar="FILE", help="TOML joint mapping for the source rig")
    p.add_argument("--target-map", metavar="FILE", help="TOML joint mapping for the target rig")
    p.add_argument("--units", dest="source_units", default="auto",
                   help="source BVH length unit: auto, m, dm, cm, mm, in, or metres per unit")
    p.add_argument("--target-units", default="auto", help="target BVH length unit (as --units)")
    add_bvh_positions_option(p, "--bvh-positions", "source BVH")
    add_bvh_positions_option(p, "--target-bvh-positions", "target BVH")
    p.add_argument("--source-base", default="auto", choices=("auto", "rest", "first"),
                   help="pose the source's T-pose reference is built from (default auto)")
    p.add_argument("--target-base", default="auto", choices=("auto", "rest", "first"),
                   help="pose the target's T-pose reference is built from (default auto)")
    p.add_argument("--align", default=DEFAULT_ALIGNMENT, choices=ALIGNMENTS,
                   help="how bones correspond between the rigs' rests: swing (each rig's bones swung onto the "
                        "canonical T-pose), rest (rotations relative to each rig's own rest, the plain rotation "
                        "copy) or matched (rest where the two rests agree within 15 degrees, swing where not); "
                        f"default {DEFAULT_ALIGNMENT}")
    p.add_argument("--animation", default="0", help="glTF or FBX source: animation (FBX: take) index or name")
    p.add_argument("--steps", type=int,
                   help=f"--refine direct: at most K solver steps (default: the solver preset's, {DirectConfig().solver.steps} "
                        f"for {DEFAULT_SOLVER}, {SolverConfig.steps} for the others; overrides --config)")
    p.add_argument("--solver", choices=tuple(SOLVER_PRESETS),
                   help=f"--refine direct: solver preset (default {DEFAULT_SOLVER}; adaptive: a searched step on the "
                        "time-smoothed gradient; quasi-newton: that with an L-BFGS memory; smoothed: the report's grid "
                        "of steps on that gradient; report: the grid on the raw gradient; overrides --config)")
    p.add_argument("--mask", choices=MASKS,
                   help=f"--refine direct: the joints it may change (default {DirectConfig.mask}: arm and leg chains, neck "
                        "and head; overrides --config)")
    p.add_argument("--contact-hold", choices=("on", "off"),
                   help="--refine direct: hold each leg while the source's foot is on the floor, so the refinement "
                        "leaves the feet where the initialisation put them (default on; overrides --config)")
    p.add_argument("--field", metavar="PATH",
                   help="--refine learned or learned+direct: a refinement field trained by `refm train-field -o DIR` "
                        "(DIR/field, with or without .safetensors) instead of the packaged one")
    p.add_argument("--config", metavar="FILE",
                   help="TOML settings ([init.ik], [refine], [refine.solver], [refine.energy], [refine.pen]; an "
                        "[energy] table of weights as before); see refm_opt/config.py")


def add_bvh_positions_option(p: argparse.ArgumentParser, flag: str, what: str) -> None:
    """Add ``flag`` choosing how a BVH file's position channels are read (see ``refm_opt.io.bvh_positions``)."""
    p.add_argument(flag, default="auto", choices=POSITION_CONVENTIONS,
                   help=f"{what}: position channels are the translation (absolute, Blender), added to the OFFSET "
                        "(relative, iClone), or auto: decided per file (default)")


def _options(args: argparse.Namespace):
    from refm_opt.config import RetargetConfig
    from refm_opt.io.config_file import read_retarget_config
    from refm_opt.pipeline import RetargetOptions

    config = RetargetConfig() if args.config is None else read_retarget_config(args.config)
    if args.field is not None and args.refine in ("none", "direct"):
        raise InputError(f"--field is the learned refinement's field: it needs --refine learned or learned+direct, "
                         f"got --refine {args.refine}", args.field)
    return RetargetOptions(
        init=args.init, refine=args.refine, fps=None if args.fps is None else check_fps(args.fps, where="--fps"),
        frames=args.frames, source_map=args.source_map,
        target_map=args.target_map, source_units=args.source_units, target_units=args.target_units,
        source_base=args.source_base, target_base=args.target_base, align=args.align, animation=args.animation,
        source_bvh_positions=args.bvh_positions, target_bvh_positions=args.target_bvh_positions, field=args.field,
        config=config.with_overrides(args.steps, args.mask, args.solver,
                                     None if args.contact_hold is None else args.contact_hold == "on"),
    )


def cmd_retarget(args: argparse.Namespace) -> int:
    from refm_opt.methods import method_name
    from refm_opt.pipeline import retarget_files

    report = retarget_files(args.source, args.target, args.output, _options(args), args.report,
                            args.report_metrics)
    print(f"wrote {args.output}: {report['frames']} frames at {report['fps']:g} fps "
          f"({report['frames'] / report['fps']:.2f} s of motion; "
          f"{method_name(report['init'], report['refine'])} in {report['wall_time_s']:.2f} s)")
    if args.report:
        print(f"report: {args.report}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from refm_opt.io.loaders import load_clip, load_target
    from refm_opt.mapping.rig_mapping import map_rig
    from refm_opt.units import skeleton_span

    path = Path(args.file)
    clip, target = None, None
    try:
        clip = load_clip(path, args.units, bvh_positions=args.bvh_positions)
    except NoAnimationError:
        pass  # a character or a bare skeleton: read as a target below
    if path.suffix.lower() in (".glb", ".gltf", ".fbx"):
        try:
            target = load_target(path)
        except InputError:
            if clip is None:
                raise
    skeleton = clip.skeleton if clip is not None else target.skeleton
    info = {
        "file": str(path),
        "joints": skeleton.num_joints,
        "end_sites": int(skeleton.is_end.sum()),
        "root": skeleton.names[0],
        "span_m": round(skeleton_span(skeleton.parents, skeleton.offsets), 4),
    }
    if clip is not None:
        info.update(unit=clip.unit, frames=clip.motion.num_frames, fps=clip.motion.fps,
                    duration_s=round((clip.motion.num_frames - 1) / clip.motion.fps, 4))
        if clip.bvh_positions is not None:
            info["bvh_positions"] = clip.bvh_positions.report()
    if target is not None and target.character is not None:
        info.update(vertices=target.character.num_vertices, triangles=int(target.character.faces.shape[0]))
    try:
        mapping = map_rig(skeleton, args.map, path)
        info["mapping"] = {"scheme": mapping.scheme, "mapped": len(mapping.mapped), "of": 65,
                           "missing": mapping.missing, "extra": mapping.extra}
    except InputError as exc:
        info["mapping"] = {"error": exc.detail}
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"file      {info['file']}")
    print(f"skeleton  {info['joints']} joints ({info['end_sites']} end sites), root {info['root']!r}, "
          f"span {info['span_m']:.3f} m")
    names = ", ".join(skeleton.names[:12]) + (" ..." if skeleton.num_joints > 12 else "")
    print(f"joints    {names}")
    if clip is not None:
        print(f"motion    {info['frames']} frames at {info['fps']:g} fps ({info['duration_s']:.2f} s), unit {info['unit']}")
    if "bvh_positions" in info:
        print(f"positions {info['bvh_positions']['convention']} ({info['bvh_positions']['reason']})")
    if "vertices" in info:
        print(f"mesh      {info['vertices']} vertices, {info['triangles']} triangles")
    m = info["mapping"]
    if "error" in m:
        print(f"mapping   not mappable: {m['error']}")
    else:
        print(f"mapping   {m['scheme']}: {m['mapped']}/65 canonical joints mapped")
        if m["missing"]:
            print(f"missing   {', '.join(m['missing'])}")
        print(f"extra     {len(m['extra'])} joints carried through" + (f": {', '.join(m['extra'][:8])}" +
                                                                       (" ..." if len(m["extra"]) > 8 else "") if m["extra"] else ""))
    if "error" in m or m["missing"]:
        print(f"hint      `refm map {path} -o map.toml` writes the mapping found, with candidates for what is missing; "
              "edit it and pass it with --map (source) or --target-map (target)")
    return 0


def _load_skeleton(path: Path, units: str, bvh_positions: str = "auto"):
    """The skeleton of any readable file: a clip's, else a target's (a character or a bare skeleton)."""
    from refm_opt.io.loaders import load_clip, load_target

    try:
        return load_clip(path, units, bvh_positions=bvh_positions).skeleton
    except NoAnimationError:
        pass  # a character or a bare skeleton: read as a target below
    return load_target(path).skeleton


def cmd_map(args: argparse.Namespace) -> int:
    from refm_opt.io.atomic import atomic_write_text
    from refm_opt.mapping.mapping_file import mapping_toml
    from refm_opt.mapping.rig_mapping import map_rig

    path = Path(args.rig)
    skeleton = _load_skeleton(path, args.units)
    mapping = map_rig(skeleton, args.map, path, strict=False)
    atomic_write_text(args.output, mapping_toml(skeleton, mapping, path.name))
    print(f"wrote {args.output}: {len(mapping.mapped)}/65 canonical joints mapped ({mapping.scheme}), "
          f"{len(mapping.missing)} commented out")
    return 0


def cmd_setup_blender(args: argparse.Namespace) -> int:
    from refm_opt.io.fbx_write import BPY_VERSION, setup_blender

    python = setup_blender(Path(args.venv) if args.venv else None)
    print(f"Blender {BPY_VERSION} (bpy) ready for FBX writing: {python}")
    return 0


def demo_files() -> tuple[Path, Path]:
    """The embedded demo clip (CMU, BVH) and character (MPFB2 CC0, GLB)."""
    base = resources.files("refm_opt").joinpath("data/demo")
    return Path(str(base.joinpath("cmu_02_01_walk.bvh"))), Path(str(base.joinpath("mpfb2_average.glb")))


DEMO_METHODS = (("copy", "copy", "none"), ("copy+direct", "copy", "direct"), ("ik", "ik", "none"),
                ("ik+direct", "ik", "direct"), ("ik+learned", "ik", "learned"))


def cmd_demo(args: argparse.Namespace) -> int:
    import time

    from refm_opt.io.atomic import atomic_write_text
    from refm_opt.io.loaders import load_clip, load_target
    from refm_opt.pipeline import REFINERS, RetargetOptions, retarget, write_motion

    clip_path, character_path = demo_files()
    out = Path(args.output)
    clip, target = load_clip(clip_path), load_target(character_path)
    methods = [m for m in DEMO_METHODS if m[2] in REFINERS.names()]  # learned: with the learned package
    print(f"demo: CMU 02_01 walk (embedded) onto an MPFB2 character (embedded), {len(methods)} methods side by side")
    rows, written = [], []
    sem_note = "not used"
    for name, init, refine in methods:
        t0 = time.perf_counter()
        try:
            result = retarget(clip, target, RetargetOptions(init=init, refine=refine), with_metrics=True)
        except InputError as e:
            if refine != "learned":
                raise
            print(f"{name}: skipped ({e})")  # no field installed, or one trained for another encoder or energy
            continue
        elapsed = time.perf_counter() - t0 - result.report["timings_s"].get("metrics", 0.0)
        stem = "walk_on_average" + ("" if name == "copy" else "_" + name.replace("+", "_"))
        paths = [out / f"{stem}.bvh", out / f"{stem}.glb"]
        for path in paths:
            write_motion(path, result)
        report = dict(result.report, outputs=[str(p) for p in paths], retarget_time_s=elapsed)
        atomic_write_text(out / f"{stem}.json", json.dumps(report, indent=2))
        written += paths + [out / f"{stem}.json"]
        rows.append((name, report["metrics"]["final"] if "metrics" in report else None, elapsed))
        sem_note = report.get("energy", {}).get("sem", sem_note)
    if all(m is not None for _, m, _ in rows):
        print(f"{'method':12s} {'limb Pen':>8s} {'Pen strict':>10s} {'Pen':>7s} {'Curv m/s2':>10s} {'foot skate':>10s} "
              f"{'Sem_sim':>8s} {'time s':>7s}")
        for name, m, elapsed in rows:
            sim = "-" if m["sem_sim"] is None else f"{m['sem_sim']:.4f}"
            skate = "-" if m["foot_skate"] is None else f"{m['foot_skate']:.3f}"
            print(f"{name:12s} {m['pen_limb']:8.4f} {m['pen_strict']:10.4f} {m['pen']:7.4f} {m['curv']:10.3f} "
                  f"{skate:>10s} {sim:>8s} {elapsed:7.2f}")
        m = rows[0][1]
        print(f"(rest-pose floor of the character: limb Pen {m['rest_pen_limb']:.4f}, strict {m['rest_pen_strict']:.4f}, "
              f"Pen {m['rest_pen']:.4f}; foot skate: m/s during the source's foot contacts; E_sem {sem_note})")
    for path in written:
        print(f"wrote {path}")
    print(f"outputs written to {out.resolve()}")
    return 0


def _mpfb2_dir(arg: str | None) -> Path:
    root = arg or os.environ.get("REFM_DATA")
    if not root:
        raise InputError("no data folder: pass --data DIR or set REFM_DATA (the folder holding mpfb2/)")
    root_p = Path(root)
    return root_p if (root_p / "base.obj").is_file() else root_p / "mpfb2"


def cmd_characters(args: argparse.Namespace) -> int:
    from refm_opt.characters.mpfb2 import PRESETS, preset_character
    from refm_opt.io.gltf_write import write_glb

    names = list(PRESETS) if args.all else [args.preset]
    if args.list:
        for n, s in PRESETS.items():
            print(f"{n:14s} {s}")
        return 0
    if names == [None]:
        raise InputError("pass --preset NAME, --all or --list")
    unknown = [n for n in names if n not in PRESETS]
    if unknown:
        raise InputError(f"unknown preset {unknown[0]!r}; known: {', '.join(PRESETS)}")
    mpfb2 = _mpfb2_dir(args.data)
    out = Path(args.output)
    for name in progress_bar(iterable=names, desc="characters", unit="char", disable=len(names) == 1):
        ch = preset_character(mpfb2, name)
        path = out / f"{name}.glb"
        write_glb(path, ch.skeleton, ch)
        print(f"wrote {path} ({ch.num_vertices} vertices, height {ch.vertices[:, 1].max():.2f} m)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="refm", description="ReFM motion retargeting toolkit")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log the stages, their timings and choices (mapping, reference pose, solver); -vv: each "
                             "solver step")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("retarget", help="retarget a clip onto a character")
    p.add_argument("source", help="source clip: .bvh, .glb, .gltf or .fbx")
    p.add_argument("--target", required=True, help="target character .glb/.gltf/.fbx (or .bvh skeleton)")
    p.add_argument("-o", "--output", required=True, help="output .bvh, .glb or .fbx (FBX needs `refm setup-blender`)")
    p.add_argument("--report", metavar="FILE.json", help="write a JSON report")
    p.add_argument("--report-metrics", choices=("all", "fast"), default="all",
                   help="the report's metrics: all, or fast (no Pen family: for long clips, where Pen skins every frame)")
    _add_retarget_options(p)
    p.set_defaults(func=cmd_retarget)

    p = sub.add_parser("info", help="print skeleton, frames, fps and mapping coverage of a file")
    p.add_argument("file")
    p.add_argument("--units", default="auto", help="BVH length unit (as retarget --units)")
    add_bvh_positions_option(p, "--bvh-positions", "BVH")
    p.add_argument("--map", metavar="FILE", help="TOML joint mapping")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("map", help="write the joint mapping auto-detection finds, as an editable TOML file")
    p.add_argument("rig", help="a clip or character (.bvh, .glb, .gltf, .fbx)")
    p.add_argument("-o", "--output", required=True, help="the TOML file to write")
    p.add_argument("--map", metavar="FILE", help="start from this TOML mapping")
    p.add_argument("--units", default="auto", help="BVH length unit (as retarget --units)")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("setup-blender", help="install Blender as a Python module into its own venv (for FBX output)")
    p.add_argument("--venv", help="the venv folder (default $REFM_BLENDER_VENV or ~/.local/share/refm/blender-VERSION)")
    p.set_defaults(func=cmd_setup_blender)

    p = sub.add_parser("demo", help="retarget the embedded CMU clip onto the embedded character")
    p.add_argument("-o", "--output", default="refm_demo", help="output folder (default ./refm_demo)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("characters", help="generate MPFB2 preset characters as GLB")
    p.add_argument("--preset", help="preset name")
    p.add_argument("--all", action="store_true", help="every preset")
    p.add_argument("--list", action="store_true", help="list the presets")
    p.add_argument("-o", "--output", default="characters", help="output folder")
    p.add_argument("--data", help="shared data folder (holding mpfb2/) or the mpfb2 folder; default $REFM_DATA")
    p.set_defaults(func=cmd_characters)

    from refm_opt.batch import command as batch

    p = sub.add_parser("batch", help="retarget many clips onto many characters (resumable; local pool or Ray)")
    batch.configure(p)
    p.set_defaults(func=batch.run)

    from refm_opt.plugins import registry

    for name, (help_text, configure, run) in registry().commands.items():
        p = sub.add_parser(name, help=help_text)
        configure(p)
        p.set_defaults(func=run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``refm`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    level = logging.WARNING if not args.verbose else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    set_quiet(args.quiet)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"refm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
