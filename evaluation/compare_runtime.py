"""Runtime comparison: the direct refinement against the learned field, on held-out clips and characters.

Pairs: the encoder's test clips (``learned.training_set.clip_splits``) x the characters no training saw
(the Quaternius ones), their first ``--max-frames`` frames; ``--quick``: the embedded demo clip and
character. Each pair is initialised by IK once; then, for each K in ``--steps`` and each method, the
refinement runs on that same initialisation in this warm process (a first untimed run per pair and
method does the builds): ``direct`` (``--refine direct``) and ``learned`` (``--refine learned`` with
``--field``, default the packaged field), with the same settings (E_pen worker, windows, solve rate,
threads); the row ``ik`` is the initialisation itself (no solve). Per run: the solve time (s), the final
energy (summed over windows), its terms, limb Pen, strict Pen, Curv, Sem_sim and foot skate.

Prints a JSON line per run, then a table of medians over pairs per method and K, and writes an
energy-versus-time plot (``--plot``, PNG: median final energy against median solve time per method, one
point per K). Usage::

    python -m evaluation.compare_runtime [--data DIR] [--pairs 6] [--max-frames 480] [--steps 1,2,4,8]
        [--field PATH] [--plot energy_time.png] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from refm_opt.config import RetargetConfig
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.pipeline import REFINERS, RetargetOptions, retarget

from evaluation.metrics import MotionEvaluator
from evaluation.script import run_script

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


def run_method(method: str, steps: int, pair, initial, field: str | None) -> tuple[float, object, dict]:
    """(solve seconds, motion, report) of one refinement of ``initial``."""
    options = RetargetOptions(init="ik", refine=method, config=RetargetConfig().with_overrides(steps=steps))
    t0 = time.perf_counter()
    if method == "learned" and field is not None:
        from learned.field.refine import refine_learned

        motion, report = refine_learned(pair, initial, options, Path(field))
    else:
        motion, report = REFINERS[method](pair, initial, options)
    return time.perf_counter() - t0, motion, report


def measure_pair(clip_path: Path, target, args) -> list[dict]:
    """Every method and K on one pair (module notes)."""
    clip = load_clip(clip_path)
    frames = f"0:{min(args.max_frames, clip.motion.num_frames)}"
    base = retarget(clip, target, RetargetOptions(init="ik", frames=frames))
    pair, initial = base.pair, base.motion
    evaluator = MotionEvaluator(target.character, map_rig(target.skeleton, None, target.path))
    source = (pair.source.skeleton, pair.source.mapping, pair.source.motion)
    rows = [{"clip": clip_path.name, "target": Path(str(target.path)).name, "method": "ik", "steps": 0, "solve_s": 0.0,
             **{k: evaluator.evaluate(initial, source)[k] for k in METRICS}}]
    methods = [m for m in args.methods.split(",") if m]
    for method in methods:
        run_method(method, 1, pair, initial, args.field)  # builds: Functions, E_pen term and worker, the field
    for steps in (int(k) for k in args.steps.split(",")):
        for method in methods:
            seconds, motion, report = run_method(method, steps, pair, initial, args.field)
            energy, terms = final_energy(report["energy"])
            metrics = evaluator.evaluate(motion, source)
            rows.append({"clip": clip_path.name, "target": rows[0]["target"], "method": method, "steps": steps,
                         "solve_s": seconds, "energy": energy, "terms": terms, **{k: metrics[k] for k in METRICS},
                         "frames": motion.num_frames})
    return rows


def summary_rows(rows: list[dict]) -> list[dict]:
    """Medians over pairs per (method, K)."""
    out = []
    for key in dict.fromkeys((r["method"], r["steps"]) for r in rows):
        group = [r for r in rows if (r["method"], r["steps"]) == key]
        med = {k: float(np.median([r[k] for r in group if r.get(k) is not None]))
               for k in ("solve_s", "energy", *METRICS) if any(r.get(k) is not None for r in group)}
        out.append({"method": key[0], "steps": key[1], "pairs": len(group), **med})
    return out


def table(summary: list[dict]) -> str:
    cols = ("method", "steps", "pairs", "solve_s", "energy", *METRICS)
    lines = ["| " + " | ".join(cols) + " |", "|---|---:|---:|" + "---:|" * (len(cols) - 3)]
    for r in summary:
        lines.append("| " + " | ".join("" if r.get(c) is None else (f"{r[c]:.4f}" if isinstance(r[c], float) else str(r[c]))
                                       for c in cols) + " |")
    return "\n".join(lines)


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
    ap.add_argument("--methods", default="direct,learned")
    ap.add_argument("--field", help="the field (path without suffix; default: the packaged one)")
    ap.add_argument("--plot", help="energy-versus-time PNG")
    ap.add_argument("--quick", action="store_true", help="the embedded demo clip and character")
    args = ap.parse_args(argv)
    rows = []
    for clip_path, target in _pairs(args):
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


if __name__ == "__main__":
    run_script(main)
