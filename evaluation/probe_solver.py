"""Probe: what the direct solver does to Pen and Curv under a few energy calibrations (not a benchmark yet).

Retargets one clip by copy, runs the projected-descent solver with E_pen for
each configuration, and prints JSON lines and a table of Pen, Pen strict and
Curv before and after. Usage::

    python -m evaluation.probe_solver [--data DIR] [--clip cmu/iclone/005_03.bvh] [--preset heavy]
        [--frames 120:240]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from scipy.ndimage import gaussian_filter1d

from evaluation.data_paths import shared_data
from evaluation.motion_metrics import curvature
from evaluation.penetration import PenetrationMetric
from refm_opt.characters.mpfb2 import preset_character
from refm_opt.energy.penetration_term import PenetrationTerm
from refm_opt.energy.terms import kappa_numpy
from refm_opt.io.gltf_write import write_glb
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.solver import EnergyProblem, SolverConfig, gradient_direction, solve


def smoothed(sigma: float):
    """A direction provider: the negative gradient low-passed over time (Gaussian, ``sigma`` frames)."""
    def provider(problem, rotations, gradient):
        return -gaussian_filter1d(gradient, sigma, axis=0, mode="nearest")
    return provider


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--clip", default="cmu/iclone/005_03.bvh")
    ap.add_argument("--preset", default="heavy")
    ap.add_argument("--frames", default="120:240")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    with tempfile.TemporaryDirectory() as tmp:
        ch = preset_character(data / "mpfb2", args.preset)
        path = Path(tmp) / "target.glb"
        write_glb(path, ch.skeleton, ch)
        target = load_target(path)
    result = retarget(load_clip(data / args.clip), target, RetargetOptions(frames=args.frames))
    rig, motion = result.pair.target, result.motion
    term = PenetrationTerm(target.character, rig.mapping)
    metric = PenetrationMetric(target.character, rig.mapping)
    base, c0 = metric.evaluate(motion), curvature(rig.skeleton, rig.mapping, motion)
    k0 = kappa_numpy(rig.skeleton, motion.rotations, motion.root_translation,
                     tuple(int(j) for j in rig.mapping.to_rig if j >= 0), 1 / 60, 1e-8)
    h = term.height
    configs = [
        ("report weights", (0.1, 0.1, 0.1, 2.0), "gradient"),
        ("no E_curv", (0.1, 0.1, 0.0, 2.0), "gradient"),
        ("unit-free", (0.1, 0.1, 0.1 / k0, 2.0 * h / 0.01), "gradient"),
        ("unit-free, smoothed 3", (0.1, 0.1, 0.1 / k0, 2.0 * h / 0.01), 3.0),
        ("unit-free, smoothed 8", (0.1, 0.1, 0.1 / k0, 2.0 * h / 0.01), 8.0),
    ]
    rows = []
    for name, w, direction in configs:
        problem = EnergyProblem(rig.skeleton, rig.mapping, motion, w[:3], pen_term=term, pen_weight=w[3])
        provider = gradient_direction if direction == "gradient" else smoothed(direction)
        t = time.perf_counter()
        res = solve(problem, provider, SolverConfig())
        elapsed = time.perf_counter() - t
        after, c1 = metric.evaluate(res.motion), curvature(rig.skeleton, rig.mapping, res.motion)
        rows.append({"config": name, "weights": list(w), "steps": res.step_sizes, "stop": res.stop_reason,
                     "time_s": elapsed, "pen": [base.pen, after.pen], "pen_strict": [base.pen_strict, after.pen_strict],
                     "curv": [c0, c1]})
    for r in rows:
        print(json.dumps(r))
    print(f"\n{args.clip} frames {args.frames} on {args.preset}")
    print(f"{'config':24s} {'steps':>5s} {'Pen':>15s} {'Pen strict':>15s} {'Curv change':>12s} {'time s':>7s}")
    for r in rows:
        rel = lambda v: 100 * (v[1] / v[0] - 1) if v[0] else 0.0  # noqa: E731
        print(f"{r['config']:24s} {len(r['steps']):5d} {r['pen'][1]:7.4f} ({rel(r['pen']):+4.0f}%) "
              f"{r['pen_strict'][1]:7.4f} ({rel(r['pen_strict']):+4.0f}%) {rel(r['curv']):+11.1f}% {r['time_s']:7.1f}")


if __name__ == "__main__":
    main()
