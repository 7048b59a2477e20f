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
from refm_opt.canonical import LIMB_JOINTS
from refm_opt.energy.energy import TERM_NAMES, build_energy, build_energy_value
from refm_opt.energy.terms import clip_matrix, kappa_numpy
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Motion, Skeleton

log = logging.getLogger(__name__)
SPINE_JOINTS = ("Spine", "Spine1", "Spine2", "Neck")
MASKS = ("core22_limbs", "limbs_spine", "all")


def editable_joints(skeleton: Skeleton, mapping: RigMapping, mask: str = "core22_limbs") -> tuple[int, ...]:
    """Rig joint indices the solver may change: ``core22_limbs`` (arm and leg chains), ``limbs_spine``, ``all``."""
    if mask == "all":
        return tuple(j for j in range(skeleton.num_joints) if not skeleton.is_end[j])
    names = LIMB_JOINTS + (SPINE_JOINTS if mask == "limbs_spine" else ())
    if mask not in MASKS:
        raise ValueError(f"unknown mask {mask!r}; known: {MASKS}")
    return tuple(sorted(mapping.rig_index(n) for n in names if mapping.rig_index(n) >= 0))


@dataclass(frozen=True)
class SolverConfig:
    """The report's solver settings."""

    steps: int = 4
    step_sizes: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
    normalise: str = "rms"  # "rms": unit RMS over editable samples; "max": the largest quaternion change is 1


class EnergyProblem:
    """The energy of motions on one skeleton around an initial motion ``m0`` (CasADi Function built once).

    Parameters
    ----------
    skeleton, mapping : the target rig.
    initial : Motion ``m0`` (T frames).
    weights : (init, smo, curv) weights.
    relative_curvature : the curv weight applies to E_curv / kappa(m0) (a relative increase) instead of E_curv.
    mask : editable joint set (see ``editable_joints``).
    pen_term : an E_pen term of the target (``energy.pen_protocol.PenTerm``: ``energy.vertex_term``,
        ``energy.sphere_term``, or an ``energy.term_worker.TermWorker`` serving one, which evaluates E_pen in a
        child process while the CasADi Function runs; see ``energy.pen_terms.pen_term_for``; optional),
        weighted by ``pen_weight``.
    pen_stride : E_pen is the mean over every ``pen_stride``-th frame (from frame 0); its gradient is zero elsewhere.
    semantic : optional embedding Function ``(Q, R) -> (D, W)`` of the target rig (E_sem, see ``energy.energy``),
        with ``sem_target`` (D, W) the source's window embeddings and ``sem_weight`` its weight.
    """

    def __init__(self, skeleton: Skeleton, mapping: RigMapping, initial: Motion,
                 weights: tuple[float, float, float] = (0.1, 0.1, 0.1), mask: str = "core22_limbs",
                 dt: float = 1.0 / 60.0, eps: float = 1e-8, pen_term=None, pen_weight: float = 0.0, pen_stride: int = 1,
                 relative_curvature: bool = False, semantic=None, sem_target: np.ndarray | None = None,
                 sem_weight: float = 0.0):
        self.skeleton = skeleton
        self.mapping = mapping
        self.initial = initial
        self.editable = editable_joints(skeleton, mapping, mask)
        self.curv_joints = tuple(int(j) for j in mapping.to_rig if j >= 0)
        self.weights = np.array(weights, float)  # a copy: relative_curvature rescales it
        self.mask = np.zeros(skeleton.num_joints, bool)
        self.mask[list(self.editable)] = True
        # Sign continuity on the editable joints only: the others stay bit-identical to m0.
        self.rot0 = np.array(initial.rotations)
        self.rot0[:, self.mask] = quat.sign_continuity(self.rot0[:, self.mask], axis=0)
        self.semantic = semantic if sem_weight > 0 else None
        key = (skeleton, initial.num_frames, self.editable, self.curv_joints, dt, eps, self.semantic)
        self.function, self.value_function = build_energy(*key), build_energy_value(*key)
        self.kappa0 = kappa_numpy(skeleton, self.rot0, initial.root_translation, self.curv_joints, dt, eps)
        if relative_curvature:
            self.weights[2] /= max(self.kappa0, 1e-9)
        self._extra = ()
        self.sem_target = None  # (D, W) the source's window embeddings, when E_sem is on
        if self.semantic is not None:
            self.weights = np.append(self.weights, sem_weight)
            self.sem_target = np.asarray(sem_target, float)
            self._extra = (self.sem_target,)
        self._R = initial.root_translation.T
        self.pen_term = pen_term if pen_weight > 0 else None
        self.pen_weight = pen_weight
        self.pen_stride = max(1, int(pen_stride))
        # Accumulated time: in the CasADi Function, evaluating E_pen, and waiting for E_pen after the
        # CasADi Function (less than pen_s when a TermWorker evaluates E_pen meanwhile).
        self.timings = {"energy_s": 0.0, "pen_s": 0.0, "pen_wait_s": 0.0}
        self._Q0 = clip_matrix(self.rot0)

    def evaluate(self, rotations: np.ndarray, need_gradient: bool = True) -> tuple[float, dict, np.ndarray | None]:
        """Total energy, terms, and gradient (T, J, 4) at rotations (T, J, 4) (sign-aligned to ``m0``).

        ``need_gradient=False`` (line-search candidates) skips every gradient and returns None for it.
        """
        t0 = time.perf_counter()
        args = (clip_matrix(rotations), self._R, self._Q0, self.kappa0, self.weights) + self._extra
        T, J = rotations.shape[:2]
        k = self.pen_stride
        pen = self.pen_term
        if pen is not None:  # submitted first: a worker-served term evaluates while the CasADi Function runs
            pen_s0 = pen.seconds
            pen.submit(rotations[::k], self.initial.root_translation[::k], need_gradient)
        try:
            out = (self.function if need_gradient else self.value_function)(*args)
        finally:
            t1 = time.perf_counter()
            if pen is not None:
                pen_result = pen.result()
        self.timings["energy_s"] += t1 - t0
        grad = np.array(out[5]).T.reshape(T, J, 4) if need_gradient else None
        terms = dict(zip(TERM_NAMES, (float(out[1]), float(out[2]), float(out[3]))))
        if self.semantic is not None:
            terms["sem"] = float(out[6] if need_gradient else out[5])
        total = float(out[0])
        if pen is not None:
            value, pen_grad, _ = pen_result
            terms["pen"] = value
            total += self.pen_weight * value
            if need_gradient:
                grad = grad.copy()
                grad[::k] += self.pen_weight * pen_grad
            self.timings["pen_s"] += pen.seconds - pen_s0
            self.timings["pen_wait_s"] += time.perf_counter() - t1
        return total, terms, grad

    def project(self, rotations: np.ndarray) -> np.ndarray:
        """``Pi``: unit quaternions on editable joints, ``m0`` elsewhere (bit for bit)."""
        out = self.rot0.copy()
        out[:, self.mask] = quat.normalize(rotations[:, self.mask])
        return out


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
    mask : (J,) bool, the editable joints (the loop zeroes the direction elsewhere).
    source_embeddings : (D, W) the source's window embeddings (E_sem's target), or None when E_sem is off.
    """

    step: int
    rotations: np.ndarray
    gradient: np.ndarray | None
    initial: Motion
    skeleton: Skeleton
    mapping: RigMapping
    mask: np.ndarray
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
        d = provider(StepContext(step, rot, grad, problem.initial, problem.skeleton, problem.mapping, problem.mask,
                                 problem.sem_target))
        d = quat.tangent_project(d, rot)
        d[:, ~problem.mask] = 0.0
        norms = np.sqrt(np.sum(d[:, problem.mask] ** 2, axis=-1))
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
    mask = problem.mask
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
