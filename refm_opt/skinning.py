"""Linear blend skinning of a ``Character`` by posed joint transforms."""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.skeleton import Character


def skin_vertices(
    character: Character,
    positions: np.ndarray,
    world_rotations: np.ndarray,
    vertex_ids: np.ndarray | None = None,
) -> np.ndarray:
    """Posed vertex positions by linear blend skinning.

    Parameters
    ----------
    character : Character with V vertices and K influences.
    positions : (T, J, 3) float, metres
        Posed world joint positions.
    world_rotations : (T, J, 4) float
        Posed world joint rotations.
    vertex_ids : (N,) int, optional
        Skin only these vertices (default all V).

    Returns
    -------
    (T, N, 3) float, metres
    """
    rest_pos, rest_rot = character.skeleton.rest_world
    # Per-joint rigid transform from rest to posed: x -> R x + t.
    delta = quat.multiply(world_rotations, quat.conjugate(rest_rot)[None])
    R = quat.to_matrix(delta)  # (T, J, 3, 3)
    t = positions - np.einsum("tjab,jb->tja", R, rest_pos)
    ids = slice(None) if vertex_ids is None else np.asarray(vertex_ids)
    v = character.vertices[ids]
    sj = character.skin_joints[ids]
    sw = character.skin_weights[ids]
    # Blend the matrices first (V*K*12) then apply once.
    Rb = np.einsum("nk,tnkab->tnab", sw, R[:, sj])
    tb = np.einsum("nk,tnka->tna", sw, t[:, sj])
    return np.einsum("tnab,nb->tna", Rb, v) + tb
