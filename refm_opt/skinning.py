"""Linear blend skinning of a ``Character`` by posed joint transforms."""

from __future__ import annotations

import weakref

import numpy as np
from scipy import sparse

from refm_opt import quaternion as quat
from refm_opt.skeleton import Character


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) of a triangle mesh (zero-area vertices get +Y)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    out = np.divide(vn, n, out=np.zeros_like(vn), where=n > 1e-20)
    out[n[:, 0] <= 1e-20] = [0.0, 1.0, 0.0]
    return out


def blend_transforms(
    character: Character, positions: np.ndarray, world_rotations: np.ndarray, vertex_ids: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Blended linear parts (N, T, 3, 3) and translations (N, T, 3) of linear blend skinning.

    A vertex ``v[n]`` (rest) goes to ``R[n, t] @ v[n] + t[n, t]`` (vertex-major layout).
    """
    rest_pos, rest_rot = character.skeleton.rest_world
    delta = quat.multiply(world_rotations, quat.conjugate(rest_rot)[None])
    R = quat.to_matrix(delta)  # (T, J, 3, 3): rigid transform of each joint from rest to posed
    t = positions - np.einsum("tjab,jb->tja", R, rest_pos)
    T, J = R.shape[:2]
    M = np.concatenate((R.reshape(T, J, 9), t), axis=-1).transpose(1, 0, 2).reshape(J, T * 12)
    W = skin_weight_matrix(character)
    if vertex_ids is not None:
        W = W[np.asarray(vertex_ids)]
    blended = np.asarray(W @ M).reshape(-1, T, 12)  # (N, T, 12)
    return blended[..., :9].reshape(-1, T, 3, 3), blended[..., 9:]


_WEIGHT_MATRICES: "weakref.WeakKeyDictionary[Character, np.ndarray]" = weakref.WeakKeyDictionary()
DENSE_WEIGHTS_MAX = 20_000_000  # V x J entries kept dense (BLAS is far faster than sparse here)


def skin_weight_matrix(character: Character):
    """(V, J) skin weight matrix of ``character``, dense when small enough, else sparse; built once."""
    W = _WEIGHT_MATRICES.get(character)
    if W is None:
        V, K = character.skin_joints.shape
        W = sparse.csr_matrix(
            (character.skin_weights.ravel(), (np.repeat(np.arange(V), K), character.skin_joints.ravel())),
            shape=(V, character.skeleton.num_joints),
        )
        if V * character.skeleton.num_joints <= DENSE_WEIGHTS_MAX:
            W = W.toarray()
        _WEIGHT_MATRICES[character] = W
    return W


def dense_weight_rows(character: Character, vertex_ids: np.ndarray) -> np.ndarray:
    """Dense skin weights (N, J) of the vertices ``vertex_ids`` (N,)."""
    W = skin_weight_matrix(character)[np.asarray(vertex_ids)]
    return W.toarray() if sparse.issparse(W) else np.asarray(W)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R[n, t] @ v[n]`` for (N, T, 3, 3) and (N, 3), as (T, N, 3)."""
    return np.einsum("ntab,nb->tna", R, v)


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
    Rb, tb = blend_transforms(character, positions, world_rotations, vertex_ids)
    v = character.vertices if vertex_ids is None else character.vertices[np.asarray(vertex_ids)]
    return _apply(Rb, v) + tb.transpose(1, 0, 2)


def skin_with_normals(
    character: Character,
    positions: np.ndarray,
    world_rotations: np.ndarray,
    rest_normals: np.ndarray,
    vertex_ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Posed vertices (T, N, 3) and unit normals (T, N, 3): rest normals (V, 3) turned by the blended linear part."""
    Rb, tb = blend_transforms(character, positions, world_rotations, vertex_ids)
    ids = slice(None) if vertex_ids is None else np.asarray(vertex_ids)
    verts = _apply(Rb, character.vertices[ids]) + tb.transpose(1, 0, 2)
    n = _apply(Rb, rest_normals[ids])
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    return verts, np.divide(n, norm, out=np.zeros_like(n), where=norm > 1e-20)
