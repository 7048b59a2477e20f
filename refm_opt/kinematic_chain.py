"""Forward kinematics on raw arrays (a parents array and offsets), for modules below the data model.

``refm_opt.kinematics`` wraps it for ``Skeleton`` and ``Motion``; the
skeleton's own rest pose uses it directly, so the data model needs no
kinematics module of its own.
"""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat


def chain_forward(
    parents: np.ndarray,
    offsets: np.ndarray,
    rotations: np.ndarray,
    root_translation: np.ndarray,
    joint_translations: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions (T, J, 3) and rotations (T, J, 4) of joints with ``parents`` (J,) (parents first).

    Parameters
    ----------
    offsets : (J, 3) rest translations in the parent's frame. rotations : (T, J, 4) local, w x y z.
    root_translation : (T, 3) position of joint 0. joint_translations : (T, J, 3), optional, replacing ``offsets``.
    """
    rotations = np.asarray(rotations, dtype=float)
    T, J = rotations.shape[:2]
    pos = np.empty((T, J, 3))
    rot = np.empty((T, J, 4))
    pos[:, 0] = root_translation
    rot[:, 0] = rotations[:, 0]
    offsets = np.asarray(offsets, dtype=float)
    for level in depth_levels(parents)[1:]:  # every joint of one depth at once: their parents are done
        p = parents[level]
        off = offsets[level] if joint_translations is None else joint_translations[:, level]
        pos[:, level] = pos[:, p] + quat.rotate(rot[:, p], off)
        rot[:, level] = quat.multiply(rot[:, p], rotations[:, level])
    return pos, rot


def depth_levels(parents: np.ndarray) -> list[np.ndarray]:
    """Joint indices grouped by depth (level 0: the root), for ``parents`` (J,) with parents first."""
    parents = np.asarray(parents)
    depth = np.zeros(parents.shape[0], np.int64)
    for j in range(1, parents.shape[0]):
        depth[j] = depth[parents[j]] + 1
    return [np.flatnonzero(depth == d) for d in range(int(depth.max(initial=0)) + 1)]
