"""The energy problem: the motion energy of one window around its initial motion, with its weights scaled.

Energy scales (``units="natural"``, what ``--refine direct`` uses). The terms keep the report's formulas
(``energy.terms``); the weights of ``EnergyConfig`` multiply each term in a natural unit so that the
report's weights are usable as they are:

- ``E_curv`` is divided by ``kappa(m0)``: our kappa is in m/s^2 (``dt`` = 1/60 s), where any edit moves it
  by whole units; relative to ``m0`` a weight of 0.1 costs 0.1 per 100 % more curvature;
- ``E_pen`` (mean penetration depth / height) is divided by 1 cm at 1.7 m (``PEN_DEPTH_UNIT``), i.e. it
  counts centimetres of mean depth;
- ``E_init``, ``E_smo`` and ``E_sem`` (1 - Sem_sim) are unit-free already.

With ``units="raw"`` each weight multiplies its term's formula (unit tests of the terms and the solver).
All of the scaling is here (``_scaled_weights``); the CasADi Functions are built once per rig, clip length
and term set (``energy.functions``).
"""

from __future__ import annotations

import time

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.canonical import LIMB_JOINTS
from refm_opt.energy.buffered import BufferedFunction
from refm_opt.energy.config import EnergyConfig
from refm_opt.energy.functions import TERM_NAMES, build_energy, build_energy_value
from refm_opt.energy.pen_protocol import PenTerm
from refm_opt.energy.terms import clip_matrix, kappa_numpy
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Motion, Skeleton

UNITS = ("natural", "raw")
PEN_DEPTH_UNIT = 0.01 / 1.7  # E_pen unit: 1 cm of mean depth on a 1.7 m character (fraction of height)
SPINE_JOINTS = ("Spine", "Spine1", "Spine2", "Neck")
HEAD_JOINTS = ("Neck", "Head")
MASKS = ("core22_limbs", "limbs_head", "limbs_spine", "all")
MASK_EXTRA_JOINTS = {"core22_limbs": (), "limbs_head": HEAD_JOINTS, "limbs_spine": SPINE_JOINTS}
# The default: the limb chains and the head, which alone can lift a chin out of the chest (ik -> ik+direct, strict
# Pen: 8 clips x 8 presets -70.0% against -61.8% with the limbs alone; all 64 shared clips x 8 presets -63.7% against
# -49.9%, both with 200 E_pen query samples and E_pen weight 2.0; Sem_sim gain and Curv the same).
DEFAULT_MASK = "limbs_head"


def editable_joints(skeleton: Skeleton, mapping: RigMapping, mask: str = DEFAULT_MASK) -> tuple[int, ...]:
    """Rig joint indices the solver may change: ``core22_limbs`` (arm and leg chains), ``limbs_head`` (and the
    neck and head), ``limbs_spine`` (and the spine and neck), ``all``."""
    if mask == "all":
        return tuple(j for j in range(skeleton.num_joints) if not skeleton.is_end[j])
    if mask not in MASKS:
        raise ValueError(f"unknown mask {mask!r}; known: {MASKS}")
    names = LIMB_JOINTS + MASK_EXTRA_JOINTS[mask]
    return tuple(sorted(mapping.rig_index(n) for n in names if mapping.rig_index(n) >= 0))


def _scaled_weights(config: EnergyConfig, units: str, kappa0: float, pen_term: PenTerm | None,
                    semantic) -> tuple[np.ndarray, float]:
    """The CasADi Function's weights ``(init, smo, curv[, sem])`` and the E_pen weight, in ``units``."""
    weights = np.array((config.init, config.smo, config.curv), float)
    pen_weight = config.pen if pen_term is not None else 0.0
    if units == "natural":
        weights[2] /= max(kappa0, 1e-9)
        if pen_term is not None:
            pen_weight = config.pen / (PEN_DEPTH_UNIT * 1.7 / pen_term.height)
    if semantic is not None:
        weights = np.append(weights, config.sem)
    return weights, pen_weight


class EnergyProblem:
    """The energy of motions on one skeleton around an initial motion ``m0`` (CasADi Function built once).

    Parameters
    ----------
    skeleton, mapping : the target rig.
    initial : Motion ``m0`` (T frames).
    config : the weights, ``dt`` and ``eps`` (``EnergyConfig``); a weight of 0 switches its term off.
    mask : editable joint set (see ``editable_joints``).
    pen_term : an E_pen term of the target (``energy.pen_protocol.PenTerm``: ``energy.vertex_term``,
        ``energy.sphere_term``, or an ``energy.term_worker.TermWorker`` serving one, which evaluates E_pen in a
        child process while the CasADi Function runs; see ``energy.pen_terms.pen_term_for``; optional).
    pen_stride : E_pen is the mean over every ``pen_stride``-th frame (from frame 0); its gradient is zero elsewhere.
    semantic : optional embedding Function ``(Q, R) -> (D, W)`` of the target rig (E_sem, see ``energy.functions``),
        with ``sem_target`` (D, W) the source's window embeddings. A Function with a ``keep_graphs`` attribute
        (``learned.casadi_embedding.EmbeddingCallback``) is told by ``evaluate`` whether a gradient may follow.
    units : how the weights apply (module notes): ``"natural"`` (the report's weights as they are) or
        ``"raw"`` (each weight multiplies its term's formula).
    freedom : optional (T, J) in [0, 1]: how much of each step the solvers take at each frame and joint
        (``refm_opt.contact_hold``: 0 holds a leg while its foot is in contact); not part of the energy.
    """

    def __init__(self, skeleton: Skeleton, mapping: RigMapping, initial: Motion, config: EnergyConfig = EnergyConfig(),
                 mask: str = DEFAULT_MASK, pen_term: PenTerm | None = None, pen_stride: int = 1,
                 semantic=None, sem_target: np.ndarray | None = None, units: str = "natural",
                 freedom: np.ndarray | None = None):
        if units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {units!r}")
        if freedom is not None and np.shape(freedom) != (initial.num_frames, skeleton.num_joints):
            raise ValueError(f"freedom must be (T, J) = {(initial.num_frames, skeleton.num_joints)}, got {np.shape(freedom)}")
        self.freedom = None if freedom is None else np.asarray(freedom, dtype=float)
        self.skeleton = skeleton
        self.mapping = mapping
        self.initial = initial
        self.config = config
        self.editable = editable_joints(skeleton, mapping, mask)
        self.curv_joints = tuple(int(j) for j in mapping.to_rig if j >= 0)
        self.editable_mask = np.zeros(skeleton.num_joints, bool)
        self.editable_mask[list(self.editable)] = True
        # Sign continuity on the editable joints only: the others stay bit-identical to m0.
        self.rot0 = np.array(initial.rotations)
        self.rot0[:, self.editable_mask] = quat.sign_continuity(self.rot0[:, self.editable_mask], axis=0)
        self.semantic = semantic if config.sem > 0 else None
        key = (skeleton, initial.num_frames, self.editable, self.curv_joints, config.dt, config.eps, self.semantic)
        self.function, self.value_function = build_energy(*key), build_energy_value(*key)
        self._calls = {True: BufferedFunction(self.function), False: BufferedFunction(self.value_function)}
        self.kappa0 = kappa_numpy(skeleton, self.rot0, initial.root_translation, self.curv_joints, config.dt, config.eps)
        self.pen_term = pen_term if config.pen > 0 else None
        self.weights, self.pen_weight = _scaled_weights(config, units, self.kappa0, self.pen_term, self.semantic)
        self._extra = ()
        self.sem_target = None  # (D, W) the source's window embeddings, when E_sem is on
        if self.semantic is not None:
            self.sem_target = np.asarray(sem_target, float)
            self._extra = (self.sem_target,)
        self._R = initial.root_translation.T
        self.pen_stride = max(1, int(pen_stride))
        # Accumulated time: in the CasADi Function, evaluating E_pen, and waiting for E_pen after the
        # CasADi Function (less than pen_s when a TermWorker evaluates E_pen meanwhile).
        self.timings = {"energy_s": 0.0, "pen_s": 0.0, "pen_wait_s": 0.0}
        self._Q0 = clip_matrix(self.rot0)

    def evaluate(self, rotations: np.ndarray, need_gradient: bool = True,
                 gradient_follows: bool = True) -> tuple[float, dict, np.ndarray | None]:
        """Total energy, terms, and gradient (T, J, 4) at rotations (T, J, 4) (sign-aligned to ``m0``).

        ``need_gradient=False`` (line-search candidates) skips every gradient and returns None for it.
        ``gradient_follows=False`` with it says that no gradient will be asked at these rotations (a solve
        whose directions need none, the last step's candidates): E_sem's encoder then runs without autograd
        (``learned.casadi_embedding``). Values are the same either way.
        """
        t0 = time.perf_counter()
        args = (clip_matrix(rotations), self._R, self._Q0, self.kappa0, self.weights) + self._extra
        T, J = rotations.shape[:2]
        k = self.pen_stride
        pen = self.pen_term
        if self.semantic is not None and hasattr(self.semantic, "keep_graphs"):
            self.semantic.keep_graphs = need_gradient or gradient_follows
        if pen is not None:  # submitted first: a worker-served term evaluates while the CasADi Function runs
            pen_s0 = pen.seconds
            pen.submit(rotations[::k], self.initial.root_translation[::k], need_gradient)
        try:
            out = self._calls[need_gradient](*args)
        finally:
            t1 = time.perf_counter()
            if pen is not None:
                pen_result = pen.result()
        self.timings["energy_s"] += t1 - t0
        grad = out[5].T.reshape(T, J, 4) if need_gradient else None
        terms = dict(zip(TERM_NAMES, (out[1].item(), out[2].item(), out[3].item())))
        if self.semantic is not None:
            terms["sem"] = (out[6] if need_gradient else out[5]).item()
        total = out[0].item()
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
        out[:, self.editable_mask] = quat.normalize(rotations[:, self.editable_mask])
        return out
