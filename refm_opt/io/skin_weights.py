"""Skin weights as file readers hand them over: checked, cut to the top influences, unbound rows bound.

One rule for every format: negative weights are refused naming the vertex
(non-finite ones the format readers refuse first); the ``MAX_INFLUENCES``
largest influences are kept and renormalised; a vertex whose weights are
all zero (helper geometry often has them) is bound fully to the joint its
mesh node hangs from, with a warning giving the count.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from refm_opt.errors import InputError

log = logging.getLogger(__name__)
MAX_INFLUENCES = 4


def top_k_weights(joints: np.ndarray, weights: np.ndarray, k: int = MAX_INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """Keep the ``k`` largest influences per vertex and renormalise.

    Parameters
    ----------
    joints, weights : (V, N) int and float.

    Returns
    -------
    (V, k) int, (V, k) float; rows whose weights sum to zero are all zero.
    """
    V, N = weights.shape
    if N < k:
        joints = np.concatenate((joints, np.zeros((V, k - N), np.int64)), axis=1)
        weights = np.concatenate((weights, np.zeros((V, k - N))), axis=1)
    order = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    j = np.take_along_axis(joints, order, axis=1)
    w = np.clip(np.take_along_axis(weights, order, axis=1), 0.0, None)
    s = w.sum(axis=1, keepdims=True)
    w = np.divide(w, s, out=np.zeros_like(w), where=s > 0)
    return j, w


def mesh_skin(joints: np.ndarray, weights: np.ndarray, node_joint: int, joint_name: str, what: str,
              path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The (V, 4) joints and weights of one mesh's vertices, by the module's rule.

    Parameters
    ----------
    joints, weights : (V, N) int and float, as the file gives them.
    node_joint : the joint the mesh node hangs from (the root when none); ``joint_name`` its name.
    what : the mesh, for messages; path : the file.
    """
    bad = np.argwhere(weights < 0)
    if bad.size:
        v, k = (int(x) for x in bad[0])
        raise InputError(f"{what}: vertex {v} has a negative skin weight {weights[v, k]:g} (slot {k})", path, f"vertex {v}")
    j4, w4 = top_k_weights(joints, weights)
    unbound = w4.sum(axis=1) == 0
    if unbound.any():
        j4[unbound], w4[unbound] = [node_joint, 0, 0, 0], [1.0, 0, 0, 0]
        log.warning("%s: %s: %d vertices have all-zero skin weights; bound to the mesh node's joint %r",
                    path, what, int(unbound.sum()), joint_name)
    return j4, w4
