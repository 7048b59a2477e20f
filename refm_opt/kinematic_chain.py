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
    for j in range(1, J):
        p = parents[j]
        off = offsets[j] if joint_translations is None else joint_translations[:, j]
        pos[:, j] = pos[:, p] + quat.rotate(rot[:, p], off)
        rot[:, j] = quat.multiply(rot[:, p], rotations[:, j])
    return pos, rot
