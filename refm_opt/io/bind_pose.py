"""World transforms of a file's joints to the data model's local terms.

Readers of formats that store world-space bind matrices (glTF inverse bind
matrices, FBX skin clusters) or evaluate world transforms per frame (FBX)
hand 4x4 matrices here; scale is removed from rotations and positions stay
in world units (metres once the reader has converted them).
"""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat


def decompose_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translations (..., 3) and rotations (..., 4, w x y z) of affine matrices (..., 4, 4), scale and shear removed.

    The rotation is the nearest one (polar decomposition by SVD; a reflection flips the last singular vector).
    """
    a = m[..., :3, :3]
    u, _, vt = np.linalg.svd(a)
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, -1] *= -1
    return m[..., :3, 3].copy(), quat.from_matrix(u @ vt)


def local_from_world(parents: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local translations and rotations from world ones.

    Parameters
    ----------
    parents : (J,) int, ``parents[0] == -1``.
    pos : (..., J, 3) world positions. rot : (..., J, 4) world rotations.

    Returns
    -------
    translations (..., J, 3) in the parent's frame (world for the root), rotations (..., J, 4) relative to the
    parent's.
    """
    tr, local = pos.copy(), rot.copy()
    par = parents[1:]
    parent_rot = quat.conjugate(rot[..., par, :])
    tr[..., 1:, :] = quat.rotate(parent_rot, pos[..., 1:, :] - pos[..., par, :])
    local[..., 1:, :] = quat.multiply(parent_rot, rot[..., 1:, :])
    return tr, local
