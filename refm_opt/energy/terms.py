"""Energy terms as CasADi Functions over a whole clip, and their NumPy twins.

Layout: a clip's local rotations ``Q`` are a (4J, T) matrix (column t stacks
the J quaternions of frame t, w, x, y, z), root translations ``R`` (3, T).
``editable`` are the joint indices the solver may change.

- ``E_init = 1/(T |Je|) sum_t sum_{j in Je} ||q[t, j] - q0[t, j]||^2``: the
  squared distance to the initial motion, with ``q0`` sign-aligned to ``q``
  by the caller (``quaternion.sign_continuity`` on both, same hemisphere).
- ``E_smo = 1/(4 (T - 2) |Je|) sum_t sum_{j in Je} ||q[t+1] - 2 q[t] + q[t-1]||^2``
  (the report's formula; 0 for T < 3).
- ``kappa = mean_{t, j in Jc} sqrt(||p[t+1] - 2 p[t] + p[t-1]||^2 / dt^4 + eps)``
  over the joints ``Jc`` (the canonical ones), FK positions ``p``;
  ``E_curv = max(0, kappa - kappa0)`` with ``kappa0 = kappa(m0)``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from refm_opt.kinematics import forward_kinematics
from refm_opt.skeleton import Skeleton

from refm_opt.energy.symbolic import fk_function


def _rows(editable: tuple[int, ...]) -> list[int]:
    return [4 * j + k for j in editable for k in range(4)]


def init_term(J: int, T: int, editable: tuple[int, ...]) -> ca.Function:
    """``E_init(Q, Q0)`` (see module notes)."""
    Q, Q0 = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("Q0", 4 * J, T)
    rows = _rows(editable)
    d = Q[rows, :] - Q0[rows, :]
    e = ca.sumsqr(d) / (T * len(editable))
    return ca.Function("E_init", [Q, Q0], [e], ["Q", "Q0"], ["E_init"])


def smooth_term(J: int, T: int, editable: tuple[int, ...]) -> ca.Function:
    """``E_smo(Q)`` (see module notes)."""
    Q = ca.MX.sym("Q", 4 * J, T)
    if T < 3:
        return ca.Function("E_smo", [Q], [ca.MX(0)], ["Q"], ["E_smo"])
    rows = _rows(editable)
    acc = Q[rows, 2:] - 2 * Q[rows, 1:-1] + Q[rows, :-2]
    e = ca.sumsqr(acc) / (4.0 * (T - 2) * len(editable))
    return ca.Function("E_smo", [Q], [e], ["Q"], ["E_smo"])


def kappa_term(skeleton: Skeleton, T: int, joints: tuple[int, ...], dt: float, eps: float) -> ca.Function:
    """``kappa(Q, R)``: mean FK joint acceleration norm (m/s^2) over ``joints`` (see module notes)."""
    J = skeleton.num_joints
    Q, R = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("R", 3, T)
    if T < 3:
        return ca.Function("kappa", [Q, R], [ca.MX(0)], ["Q", "R"], ["kappa"])
    fk = fk_function(skeleton, np.array(joints)).map(T)
    P = fk(Q, R)  # (3M, T)
    acc = (P[:, 2:] - 2 * P[:, 1:-1] + P[:, :-2]) / dt**2
    M = len(joints)
    sq = ca.reshape(acc * acc, 3, M * (T - 2))  # one column per (joint, frame)
    norms = ca.sqrt(ca.sum1(sq) + eps)
    return ca.Function("kappa", [Q, R], [ca.sum2(norms) / (M * (T - 2))], ["Q", "R"], ["kappa"])


def clip_matrix(rotations: np.ndarray) -> np.ndarray:
    """(T, J, 4) rotations -> (4J, T) matrix (the CasADi layout)."""
    T, J, _ = rotations.shape
    return rotations.reshape(T, 4 * J).T


def init_numpy(rotations: np.ndarray, rotations0: np.ndarray, editable: tuple[int, ...]) -> float:
    """NumPy twin of ``init_term``: (T, J, 4) rotations and initial rotations."""
    e = list(editable)
    return float(np.sum((rotations[:, e] - rotations0[:, e]) ** 2) / (rotations.shape[0] * len(e)))


def smooth_numpy(rotations: np.ndarray, editable: tuple[int, ...]) -> float:
    """NumPy twin of ``smooth_term``."""
    T = rotations.shape[0]
    if T < 3:
        return 0.0
    q = rotations[:, list(editable)]
    return float(np.sum((q[2:] - 2 * q[1:-1] + q[:-2]) ** 2) / (4.0 * (T - 2) * len(editable)))


def kappa_numpy(skeleton: Skeleton, rotations: np.ndarray, root: np.ndarray, joints: tuple[int, ...],
                dt: float, eps: float) -> float:
    """NumPy twin of ``kappa_term``: (T, J, 4) rotations, (T, 3) root translation."""
    if rotations.shape[0] < 3:
        return 0.0
    pos, _ = forward_kinematics(skeleton, rotations, root)
    p = pos[:, list(joints)]
    acc = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    return float(np.mean(np.sqrt(np.sum(acc * acc, axis=-1) + eps)))
