"""Rest-to-posed joint transforms as a CasADi function of the clip's rotations, with its reverse mode.

Each joint's transform ``x -> R x + t`` takes a rest-pose world point
attached to the joint to its posed world position. Layout per joint: 12
numbers, ``R`` column-major then ``t``. Penetration terms compute their
values from these transforms in NumPy, then pull gradients with respect to
the transforms back to the rotations through the reverse-mode function
(built once per clip length).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from refm_opt.energy.buffered import BufferedFunction
from refm_opt.energy.symbolic import fk_symbolic, qmul, qrotate
from refm_opt.energy.terms import clip_matrix
from refm_opt.skeleton import Skeleton


def joint_transforms_symbolic(sk: Skeleton, q, root):
    """(J, 12) SX: rest-to-posed transform of each joint, R column-major then t."""
    J = sk.num_joints
    rest_pos, rest_rot = sk.rest_world
    pos, rot = fk_symbolic(sk, q, root)
    cols = []
    for j in range(J):
        conj = ca.DM([rest_rot[j, 0], -rest_rot[j, 1], -rest_rot[j, 2], -rest_rot[j, 3]])
        d = qmul(rot[j], conj)
        R = ca.horzcat(*[qrotate(d, ca.DM(e)) for e in np.eye(3)])
        t = pos[j] - ca.mtimes(R, ca.DM(rest_pos[j]))
        cols.append(ca.vertcat(ca.reshape(R, 9, 1), t))
    return ca.horzcat(*cols).T


def apply_columns(B: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R @ v`` for transforms B (..., 12) (R column-major in B[..., :9]) and vectors v (..., 3)."""
    return B[..., 0:3] * v[..., 0:1] + B[..., 3:6] * v[..., 1:2] + B[..., 6:9] * v[..., 2:3]


def point_gradient(g_p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Gradient (..., 12) with respect to a transform of ``g . (R v + t)``, for g_p and v (..., 3)."""
    gR = np.concatenate([g_p * v[..., b:b + 1] for b in range(3)], axis=-1)  # d/dR[:, b] = g v_b
    return np.concatenate((gR, g_p), axis=-1)


class JointTransformMap:
    """``transforms`` (T, J, 12) of a clip and ``pullback`` of gradients to (T, J, 4) rotations."""

    def __init__(self, skeleton: Skeleton):
        self.skeleton = skeleton
        J = skeleton.num_joints
        q, root = ca.SX.sym("q", 4 * J), ca.SX.sym("root", 3)
        self.function = ca.Function("fkA", [q, root], [joint_transforms_symbolic(skeleton, q, root)], ["q", "root"], ["A"])
        self._mapped: dict[int, tuple[BufferedFunction, BufferedFunction]] = {}

    def _functions(self, T: int) -> tuple[BufferedFunction, BufferedFunction]:
        if T not in self._mapped:  # built once per clip length
            self._mapped[T] = (BufferedFunction(self.function.map(T)), BufferedFunction(self.function.reverse(1).map(T)))
        return self._mapped[T]

    def transforms(self, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
        """(T, J, 12) transforms for local rotations (T, J, 4) and root translations (T, 3), metres."""
        T, J = rotations.shape[:2]
        fka, _ = self._functions(T)
        return fka(clip_matrix(rotations), root.T)[0].reshape(J, T, 12).transpose(1, 0, 2)

    def pullback(self, rotations: np.ndarray, root: np.ndarray, grad_transforms: np.ndarray) -> np.ndarray:
        """dE/drotations (T, J, 4) from dE/dtransforms (T, J, 12) at (rotations, root)."""
        T, J = rotations.shape[:2]
        _, rev = self._functions(T)
        adj = rev(clip_matrix(rotations), root.T, None, grad_transforms.transpose(1, 0, 2).reshape(J, 12 * T))
        return adj[0].T.reshape(T, J, 4)
