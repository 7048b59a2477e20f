"""Projected descent with an energy-monitored line search (the report's "direct optimisation").

Up to K steps; each takes a direction from a *direction provider* (the
projected negative energy gradient here, a learned field later), given a
``StepContext`` (step index, current rotations, the gradient if the
provider declares ``needs_gradient``, the initial motion, the target rig,
the editable mask and the window's source embeddings); a provider that
needs no gradient makes the loop evaluate none (value-only evaluations
throughout). The loop projects
it on each quaternion's tangent space and onto the editable joints,
normalises it over the clip, tries the step sizes A = {0, 0.02, 0.05, 0.1}
and keeps the candidate of lowest energy; it stops when 0 wins. The
candidate after a step is ``Pi(m) = M * quatnorm(m) + (1 - M) * m0``, so
energies never increase and non-editable joints stay bit-identical to the
initialisation.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.errors import InputError
from refm_opt.energy.problem import EnergyProblem
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Motion, Skeleton

log = logging.getLogger(__name__)
@dataclass(frozen=True)
class SolverConfig:
    """The report's solver settings."""

    steps: int = 4
    step_sizes: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
    normalise: str = "rms"  # "rms": unit RMS over editable samples; "max": the largest quaternion change is 1

    def __post_init__(self) -> None:
        if self.normalise not in ("rms", "max"):
            raise InputError(f"normalise must be 'rms' or 'max', got {self.normalise!r}")
        if not self.step_sizes or min(self.step_sizes) < 0:
            raise InputError(f"step_sizes must be non-negative numbers, got {self.step_sizes!r}")


@dataclass(frozen=True)
class StepContext:
    """What a direction provider is given at one solver step (it holds no other state).

    Attributes
    ----------
    step : 0-based step index (< ``SolverConfig.steps``).
    rotations : (T, J, 4) current local rotations of the target rig.
    gradient : (T, J, 4) dE/drotations there, or None when the provider does not need it.
    initial : Motion, the initialisation ``m0`` of the window (fps, root path).
    skeleton, mapping : the target rig.
    editable_mask : (J,) bool, the editable joints (the loop zeroes the direction elsewhere).
    source_embeddings : (D, W) the source's window embeddings (E_sem's target), or None when E_sem is off.
    """

    step: int
    rotations: np.ndarray
    gradient: np.ndarray | None
    initial: Motion
    skeleton: Skeleton
    mapping: RigMapping
    editable_mask: np.ndarray
    source_embeddings: np.ndarray | None


class DirectionProvider(Protocol):
    """Gives a descent direction (T, J, 4) for a ``StepContext``; the solver projects and normalises it.

    ``needs_gradient``: whether the context must carry the gradient (False: the loop evaluates none).
    """

    needs_gradient: bool

    def __call__(self, context: StepContext) -> np.ndarray: ...


class GradientDirection:
    """The reference provider: the negative energy gradient."""

    needs_gradient = True

    def __call__(self, context: StepContext) -> np.ndarray:
        return -context.gradient


gradient_direction = GradientDirection()


@dataclass(frozen=True)
class SolveResult:
    """Outcome of ``solve``: the motion and how it got there."""

    motion: Motion
    energy_history: list[float]
    term_history: list[dict]
    step_sizes: list[float]
    stop_reason: str
    timings_s: dict = field(default_factory=dict)

    @property
    def steps_accepted(self) -> int:
        return len(self.step_sizes)


def solve(problem: EnergyProblem, provider: DirectionProvider = gradient_direction,
          config: SolverConfig = SolverConfig()) -> SolveResult:
    """Refine ``problem.initial`` by projected descent with line search (see module notes)."""
    t0 = time.perf_counter()
    with_gradient = bool(provider.needs_gradient)
    rot = problem.project(problem.rot0)
    energy, terms, grad = problem.evaluate(rot, need_gradient=with_gradient)
    energies, term_hist, accepted = [energy], [terms], []
    reason = "max_steps"
    n_evals = 1
    line_search = 0.0
    for step in range(config.steps):
        d = provider(StepContext(step, rot, grad, problem.initial, problem.skeleton, problem.mapping,
                                 problem.editable_mask, problem.sem_target))
        d = quat.tangent_project(d, rot)
        d[:, ~problem.editable_mask] = 0.0
        norms = np.sqrt(np.sum(d[:, problem.editable_mask] ** 2, axis=-1))
        scale = float(norms.max() if config.normalise == "max" else np.sqrt(np.mean(norms**2)))
        if scale < 1e-12:
            reason = "zero_direction"
            break
        d /= scale
        best = (energy, terms, rot, 0.0)
        t_search = time.perf_counter()
        for a in config.step_sizes:
            if a == 0.0:
                continue
            cand = problem.project(rot + a * d)
            e, t, _ = problem.evaluate(cand, need_gradient=False)
            n_evals += 1
            if e < best[0]:
                best = (e, t, cand, a)
        line_search += time.perf_counter() - t_search
        if best[3] == 0.0:
            reason = "no_improvement"
            break
        energy, terms, rot, a = best
        if with_gradient and step + 1 < config.steps:  # the last step's gradient would go unused
            _, _, grad = problem.evaluate(rot)
            n_evals += 1
        energies.append(energy)
        term_hist.append(terms)
        accepted.append(a)
    m0 = problem.initial
    motion = Motion(rot, m0.root_translation, m0.fps, m0.joint_translations)
    log.debug("solve %d frames: steps %s, energy %.6g -> %.6g, %s, %d evaluations, %.3f s", m0.num_frames,
              accepted, energies[0], energies[-1], reason, n_evals, time.perf_counter() - t0)
    return SolveResult(motion, energies, term_hist, accepted, reason,
                       {"total": time.perf_counter() - t0, "energy_evaluations": n_evals, "line_search": line_search})


LONG_STEP_SIZES = (0.0, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001)


def solve_converged(problem: EnergyProblem, provider: DirectionProvider = gradient_direction,
                    max_steps: int = 100, lbfgs_iterations: int = 100) -> SolveResult:
    """The lowest energy we can reach, as the reference for how far the K-step solve gets.

    Two stages on the same energy: the projected descent with up to ``max_steps`` steps and finer step
    sizes (``LONG_STEP_SIZES``), then L-BFGS from there with the editable quaternions parametrised as
    ``q = u / |u|`` (unconstrained; dE/du is the tangent projection of dE/dq over |u|). E_pen's
    correspondences are refreshed at every evaluation, so the energy is only piecewise smooth: L-BFGS
    stops where its line search can no longer descend. Returns the better of the two stages.
    """
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    long = solve(problem, provider, SolverConfig(steps=max_steps, step_sizes=LONG_STEP_SIZES, normalise="max"))
    mask = problem.editable_mask
    base = long.motion.rotations
    shape = base[:, mask].shape
    best = {"energy": long.energy_history[-1], "rotations": base, "terms": long.term_history[-1]}
    evaluations = [0]

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        u = x.reshape(shape)
        rot = base.copy()
        rot[:, mask] = quat.normalize(u)
        e, t, g = problem.evaluate(rot)
        evaluations[0] += 1
        if e < best["energy"]:
            best.update(energy=e, rotations=rot, terms=t)
        q, gq = rot[:, mask], g[:, mask]
        gu = (gq - np.sum(gq * q, axis=-1, keepdims=True) * q) / np.linalg.norm(u, axis=-1, keepdims=True)
        return e, gu.ravel()

    res = minimize(fun, base[:, mask].ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": lbfgs_iterations, "ftol": 1e-12, "gtol": 1e-12})
    m0 = problem.initial
    motion = Motion(best["rotations"], m0.root_translation, m0.fps, m0.joint_translations)
    history = long.energy_history + ([best["energy"]] if best["energy"] < long.energy_history[-1] else [])
    return SolveResult(motion, history, long.term_history + [best["terms"]], long.step_sizes,
                       f"descent: {long.stop_reason}; L-BFGS: {res.message}",
                       {"total": time.perf_counter() - t0,
                        "energy_evaluations": long.timings_s["energy_evaluations"] + evaluations[0]})
