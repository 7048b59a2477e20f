"""Runtime comparison: the direct refinement against the learned field, on held-out clips and characters.

Pairs: the encoder's test clips (``learned.training_set.clip_splits``) x the characters no training saw
(the Quaternius ones), their first ``--max-frames`` frames; ``--quick``: the embedded demo clip and
character. Each pair is initialised by IK once; the rows ``copy`` and ``ik`` are the initialisations
themselves (no solve). Then, for each K in ``--steps`` and each method of ``--methods``, the refinement
runs on that same initialisation in this warm process (a first untimed run per pair and method does the
builds), with the same settings (E_pen worker, windows, solve rate, threads):

- ``direct`` (``--refine direct``);
- ``learned`` (``--refine learned`` with ``--field``, default the packaged field);
- ``learned+direct`` (the field's K steps, then K direct ones);
- ``learned(flow)``: ``--refine learned`` with ``--flow-field`` (a field trained with ``--target flow``);
- ``converged`` (once per pair, K = 0 in its rows): ``solver.solve_converged`` in every window with
  ``--converged`` descent steps and as many L-BFGS iterations, the reference the others are measured against.

Per run: the solve time (s, builds excluded), the final energy (summed over windows), its terms, limb Pen,
strict Pen, Curv, Sem_sim, foot skate and the target's vertex count. ``--end-to-end``: per pair and method
(not ``converged``), the wall time of ``refm retarget --init ik --refine METHOD --steps 4`` in a fresh
process (start-up, loading, IK and builds included; ``--field`` for a field other than the packaged one,
``learned(flow)`` as ``--refine learned --field`` the flow field). ``runtime_scaling`` adds the batch
throughput (``--batch-sizes``; ``--batch-processes`` with the clips dealt into processes) and the cost
against clip length (``--lengths``) and vertex count (``--vertex-levels``).

Prints a JSON line per run, then a table of medians over pairs per method and K, and writes an
energy-versus-time plot (``--plot``, PNG: median final energy against median solve time per method, one
point per K). Usage::

    python -m evaluation.compare_runtime [--data DIR] [--pairs 6] [--max-frames 480] [--steps 1,2,4,8]
        [--methods direct,learned,learned+direct,converged] [--field PATH] [--flow-field PATH]
        [--converged 40] [--end-to-end] [--batch-sizes 1,8,64] [--batch-processes 2] [--lengths 60,240,960,3840]
        [--vertex-levels 0,1,2] [--plot energy_time.png] [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from refm_opt.config import RetargetConfig
from refm_opt.errors import InputError
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.pipeline import REFINERS, RetargetOptions, retarget
from refm_opt.refine_direct import refine_direct
from refm_opt.solver import solve_converged

from evaluation.metrics import MotionEvaluator
from evaluation.script import run_script
from evaluation.tables import markdown_table

METRICS = ("pen_limb", "pen_strict", "curv", "sem_sim", "foot_skate")


def _pairs(args) -> list[tuple[Path, object]]:
    if args.quick:
        from refm_opt.cli import demo_files

        clip, character = demo_files()
        return [(Path(clip), load_target(character))]
    from learned.character_pool import character_pool
    from learned.training_set import clip_splits
    from refm_opt.data_paths import shared_clips, shared_data, spread

    data = shared_data(args.data)
    test = [c for c, s in clip_splits(shared_clips(data)).items() if s == "test"]
    chars = list(character_pool(data, 0, presets=False).values())
    pairs = [(c, t) for c in test for t in chars]
    return spread(pairs, args.pairs)


def final_energy(report: dict) -> tuple[float, dict]:
    """The final energy summed over windows and its terms, from a refinement's ``energy`` report."""
    history, terms = report["history"], report["terms"]
    if history and isinstance(history[0], list):  # several windows
        finals = [t["final"] for t in terms]
        return float(sum(h[-1] for h in history)), {k: float(sum(f[k] for f in finals)) for k in finals[0]}
    return float(history[-1]), {k: float(v) for k, v in terms["final"].items()}


LEARNED = ("learned", "learned+direct", "learned(flow)")


def cli_refinement(method: str, args) -> list[str]:
    """The ``refm retarget`` options that run ``method`` (with ``args``' fields)."""
    field = args.flow_field if method == "learned(flow)" else args.field if method in LEARNED else None
    refine = "learned" if method == "learned(flow)" else method
    return ["--refine", refine] + ([] if field is None else ["--field", str(field)])


def run_method(method: str, steps: int, pair, initial, args) -> tuple[float, object, dict]:
    """(solve seconds, motion, report) of one refinement of ``initial`` (module notes)."""
    options = RetargetOptions(init="ik", refine=method, config=RetargetConfig().with_overrides(steps=steps))
    t0 = time.perf_counter()
    if method in LEARNED:
        from learned.field.refine import refine_learned

        field = args.flow_field if method == "learned(flow)" else args.field
        motion, report = refine_learned(pair, initial, options, None if field is None else Path(field),
                                        with_direct=method == "learned+direct")
    elif method == "converged":
        motion, report = refine_direct(pair, initial, options.config.refine, solve_fn=converged_solve(args.converged))
    else:
        motion, report = REFINERS[method](pair, initial, options)
    return time.perf_counter() - t0, motion, report


def converged_solve(steps: int):
    """A ``refine_direct`` ``solve_fn``: ``solve_converged`` with ``steps`` descent steps and L-BFGS iterations."""
    return lambda problem, provider, _: solve_converged(problem, provider, steps, steps)


def end_to_end_seconds(clip_path: Path, target_path, frames: int, refinement: list[str], folder: Path) -> float:
    """Wall time of ``refm retarget --init ik REFINEMENT --steps 4`` on the pair in a fresh process
    (``refinement``: ``cli_refinement``'s options)."""
    out = folder / "e2e.bvh"
    command = [sys.executable, "-m", "refm_opt.cli", "retarget", str(clip_path), "--target", str(target_path), "-o",
               str(out), "--init", "ik", *refinement, "--steps", "4", "--frames", f"0:{frames}"]
    t0 = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {done.stderr.strip()[-400:]}")
    return seconds


def measure_pair(clip_path: Path, target, args) -> list[dict]:
    """Every method and K on one pair (module notes)."""
    clip = load_clip(clip_path)
    frames = f"0:{min(args.max_frames, clip.motion.num_frames)}"
    base = retarget(clip, target, RetargetOptions(init="ik", frames=frames))
    pair, initial = base.pair, base.motion
    evaluator = MotionEvaluator(target.character, map_rig(target.skeleton, None, target.path))
    source = (pair.source.skeleton, pair.source.mapping, pair.source.motion)
    copy = retarget(clip, target, RetargetOptions(init="copy", frames=frames)).motion
    vertices = target.character.num_vertices
    rows = [{"clip": clip_path.name, "target": Path(str(target.path)).name, "method": name, "steps": 0, "solve_s": 0.0,
             "vertices": vertices, **{k: metrics[k] for k in METRICS}}
            for name, metrics in (("copy", evaluator.evaluate(copy, source)), ("ik", evaluator.evaluate(initial, source)))]

    def row(method: str, steps: int, seconds: float, motion, report: dict) -> dict:
        energy, terms = final_energy(report["energy"])
        metrics = evaluator.evaluate(motion, source)
        return {"clip": clip_path.name, "target": rows[0]["target"], "method": method, "steps": steps,
                "solve_s": seconds, "energy": energy, "terms": terms, **{k: metrics[k] for k in METRICS},
                "frames": motion.num_frames, "vertices": vertices}

    methods = [m for m in args.methods.split(",") if m and m != "converged"]
    for method in methods:
        run_method(method, 1, pair, initial, args)  # builds: Functions, E_pen term and worker, the field
    for steps in (int(k) for k in args.steps.split(",")):
        rows += [row(method, steps, *run_method(method, steps, pair, initial, args)) for method in methods]
    if "converged" in args.methods.split(","):
        rows.append(row("converged", 0, *run_method("converged", 0, pair, initial, args)))
    if args.end_to_end:
        with tempfile.TemporaryDirectory() as folder:
            for method in methods:
                rows.append({"clip": clip_path.name, "target": rows[0]["target"], "method": method, "steps": 4,
                             "end_to_end_s": end_to_end_seconds(clip_path, target.path, len(initial.rotations),
                                                                cli_refinement(method, args), Path(folder))})
    return rows


def summary_rows(rows: list[dict]) -> list[dict]:
    """Medians over pairs per (method, K); the end-to-end times joined to their method's K = 4 row."""
    out = []
    timed = [r for r in rows if "end_to_end_s" not in r]
    for key in dict.fromkeys((r["method"], r["steps"]) for r in timed):
        group = [r for r in timed if (r["method"], r["steps"]) == key]
        med = {k: float(np.median([r[k] for r in group if r.get(k) is not None]))
               for k in ("solve_s", "energy", *METRICS) if any(r.get(k) is not None for r in group)}
        ends = [r["end_to_end_s"] for r in rows if "end_to_end_s" in r and (r["method"], r["steps"]) == key]
        if ends:
            med["end_to_end_s"] = float(np.median(ends))
        out.append({"method": key[0], "steps": key[1], "pairs": len(group), **med})
    return out


SUMMARY_COLUMNS = ("method", "steps", "pairs", "solve_s", "end_to_end_s", "energy", *METRICS)


def table(summary: list[dict]) -> str:
    return markdown_table(summary, SUMMARY_COLUMNS)


def plot(summary: list[dict], path: Path) -> None:
    """Median final energy against median solve time, one line per refinement method over K."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for method in dict.fromkeys(r["method"] for r in summary if "energy" in r):
        pts = sorted((r["solve_s"], r["energy"], r["steps"]) for r in summary if r["method"] == method)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=method)
        for t, e, k in pts:
            ax.annotate(f"K={k}", (t, e), fontsize=7)
    ax.set_xlabel("solve time per clip (s, median)")
    ax.set_ylabel("final energy (median)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--pairs", type=int, default=6, help="held-out (clip, character) pairs, spread over the set")
    ap.add_argument("--max-frames", type=int, default=480, help="frames of each clip (from its start)")
    ap.add_argument("--steps", default="1,2,4,8", help="the K values")
    ap.add_argument("--methods", default="direct,learned,learned+direct,converged",
                    help="of direct, learned, learned+direct, learned(flow), converged")
    ap.add_argument("--field", help="the field (path without suffix; default: the packaged one)")
    ap.add_argument("--flow-field", help="a field trained with --target flow: adds the method learned(flow)")
    ap.add_argument("--converged", type=int, default=40,
                    help="the converged reference's descent steps and L-BFGS iterations per window")
    ap.add_argument("--end-to-end", action="store_true", help="also time the CLI per pair and method (fresh processes)")
    ap.add_argument("--batch-sizes", default="", help="learned batch sizes for the throughput (e.g. 1,8,64)")
    ap.add_argument("--batch-frames", type=int, default=120, help="frames of each clip of the throughput run")
    ap.add_argument("--batch-processes", type=int, default=1,
                    help="N > 1: also both methods with the throughput clips dealt into N processes")
    ap.add_argument("--lengths", default="", help="clip lengths (frames at 60 fps) for the cost-length run")
    ap.add_argument("--vertex-levels", default="",
                    help="subdivisions of the first pair's mesh for the cost-vertex-count run (e.g. 0,1,2)")
    ap.add_argument("--plot", help="energy-versus-time PNG")
    ap.add_argument("--quick", action="store_true", help="the embedded demo clip and character")
    args = ap.parse_args(argv)
    if args.flow_field and "learned(flow)" not in args.methods.split(","):
        args.methods += ",learned(flow)"
    unknown = [m for m in args.methods.split(",") if m and m not in ("direct", "converged", *LEARNED)]
    if unknown:
        raise InputError(f"unknown method {unknown[0]!r}; known: direct, learned, learned+direct, learned(flow), "
                         "converged")
    if "learned(flow)" in args.methods.split(",") and not args.flow_field:
        raise InputError("the method learned(flow) needs --flow-field")
    rows = []
    pairs = _pairs(args)
    for clip_path, target in pairs:
        for row in measure_pair(clip_path, target, args):
            rows.append(row)
            print(json.dumps(row), flush=True)
    summary = summary_rows(rows)
    for row in summary:
        print(json.dumps({"summary": row}))
    print(table(summary))
    if args.plot:
        plot(summary, Path(args.plot))
        print(f"wrote {args.plot}")
    if args.batch_sizes or args.lengths or args.vertex_levels:
        from evaluation.runtime_scaling import run_scaling

        run_scaling(pairs, args)


if __name__ == "__main__":
    run_script(main)
