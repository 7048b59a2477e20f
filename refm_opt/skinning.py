"""Linear blend skinning of a ``Character`` by posed joint transforms."""

from __future__ import annotations

import weakref

import numpy as np
from scipy import sparse

from refm_opt import quaternion as quat
from refm_opt.skeleton import Character, Skeleton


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


def welded(vertices: np.ndarray) -> np.ndarray:
    """(V,) index of the first vertex at exactly the same position as each vertex of ``vertices`` (V, 3).

    Exporters split a smooth surface's vertices along UV seams and hard edges (one in seven of the Quaternius
    characters' vertices): by index the mesh then has open borders and half normals there, by position it is
    closed.
    """
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


def welded_vertex_normals(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """``vertex_normals`` (V, 3) of the mesh welded by position: vertices at one position share the normal of
    every face around it. ``weld``: ``welded(vertices)`` when the caller has it already."""
    weld = welded(vertices) if weld is None else weld
    return vertex_normals(vertices, weld[faces])[weld]


def open_border(faces: np.ndarray, keep: np.ndarray, weld: np.ndarray) -> np.ndarray:
    """(V,) bool: vertices on edges used by exactly one of the faces whose vertices are all in ``keep``, on the
    mesh welded by position (``weld``: ``skinning.welded``), so that UV seams are not borders."""
    f = weld[faces[np.all(keep[faces], axis=1)]]
    border = np.zeros(keep.shape[0], bool)
    if f.size == 0:
        return border
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    border[uniq[counts == 1].ravel()] = True
    return border[weld]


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


def joint_transforms(skeleton: Skeleton, positions: np.ndarray, world_rotations: np.ndarray) -> np.ndarray:
    """Rest-to-posed transform of every joint (T, J, 12): ``R`` column-major then ``t`` (metres), the layout of
    ``energy.joint_transforms`` (whose CasADi twin it equals), from posed positions (T, J, 3) and world
    rotations (T, J, 4)."""
    rest_pos, rest_rot = skeleton.rest_world
    R = quat.to_matrix(quat.multiply(world_rotations, quat.conjugate(rest_rot)[None]))  # (T, J, a, c)
    t = positions - np.einsum("tjab,jb->tja", R, rest_pos)
    T, J = R.shape[:2]
    return np.concatenate((R.transpose(0, 1, 3, 2).reshape(T, J, 9), t), axis=-1)


def _weighted_points(character: Character, points: np.ndarray, vertex_ids: np.ndarray, homogeneous: bool) -> sparse.csr_matrix:
    """Sparse (N, J C) matrix with entries ``w[v, j] * p_v[c]``: p = (x, y, z[, 1]) of ``points`` (N, 3), C = 3 or 4."""
    joints, weights = character.skin_joints[vertex_ids], character.skin_weights[vertex_ids]
    N, K = joints.shape
    p = np.concatenate((points, np.ones((N, 1))), axis=1) if homogeneous else points
    C = p.shape[1]
    rows = np.repeat(np.arange(N), K * C)
    cols = (joints[:, :, None] * C + np.arange(C)).ravel()
    vals = (weights[:, :, None] * p[:, None, :]).ravel()
    return sparse.csr_matrix((vals, (rows, cols)), shape=(N, character.skeleton.num_joints * C))


class BlendSkinner:
    """Linear blend skinning of (some of) a character's vertices, and optionally normals, as sparse products.

    A posed vertex is ``sum_j w[v, j] (R_j x_v + t_j)``, i.e. the row ``w[v, j] (x_v, 1)`` of a sparse
    (N, 4 J) matrix times the stacked transforms (4 J, 3 T): one product skins every frame. Normals use
    the linear parts only and are renormalised (zero-length normals stay zero).

    Parameters
    ----------
    character : the skinned character (V vertices, K influences).
    rest_normals : (V, 3) unit rest normals, or None for positions only.
    vertex_ids : (N,) int vertices to skin (default all V).
    """

    def __init__(self, character: Character, rest_normals: np.ndarray | None = None, vertex_ids: np.ndarray | None = None):
        ids = np.arange(character.num_vertices) if vertex_ids is None else np.asarray(vertex_ids)
        self.character = character
        self._points = _weighted_points(character, character.vertices[ids], ids, homogeneous=True)
        self._normals = None if rest_normals is None else _weighted_points(character, rest_normals[ids], ids, homogeneous=False)

    def _stacked(self, positions: np.ndarray, world_rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stacked transforms (4 J, 3 T) for points and linear parts (3 J, 3 T) for normals."""
        A = joint_transforms(self.character.skeleton, positions, world_rotations)
        T, J = A.shape[:2]
        lin = A[..., :9].reshape(T, J, 3, 3).transpose(1, 2, 0, 3)  # (J, c, T, a): column c of R, row a
        full = np.concatenate((lin, A[..., 9:].transpose(1, 0, 2)[:, None]), axis=1).reshape(4 * J, 3 * T)
        return full, lin.reshape(3 * J, 3 * T)

    def vertices(self, positions: np.ndarray, world_rotations: np.ndarray) -> np.ndarray:
        """Posed vertices (T, N, 3), metres, for posed joints (T, J, 3) and world rotations (T, J, 4)."""
        full, _ = self._stacked(positions, world_rotations)
        T = positions.shape[0]
        return np.asarray(self._points @ full).reshape(-1, T, 3).transpose(1, 0, 2)

    def vertices_and_normals(self, positions: np.ndarray, world_rotations: np.ndarray,
                             unit: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Posed vertices (T, N, 3) and normals (T, N, 3), unit length unless ``unit=False`` (the blended
        linear parts applied to the rest normals: the same directions, for a caller that needs only signs of
        dot products); needs ``rest_normals``."""
        if self._normals is None:
            raise ValueError("BlendSkinner was built without rest normals")
        full, lin = self._stacked(positions, world_rotations)
        T = positions.shape[0]
        verts = np.asarray(self._points @ full).reshape(-1, T, 3).transpose(1, 0, 2)
        n = np.asarray(self._normals @ lin).reshape(-1, T, 3).transpose(1, 0, 2)
        if not unit:
            return verts, n
        norm = np.linalg.norm(n, axis=-1, keepdims=True)
        return verts, np.divide(n, norm, out=np.zeros_like(n), where=norm > 1e-20)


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
    return BlendSkinner(character, vertex_ids=vertex_ids).vertices(positions, world_rotations)


def skin_with_normals(
    character: Character,
    positions: np.ndarray,
    world_rotations: np.ndarray,
    rest_normals: np.ndarray,
    vertex_ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Posed vertices (T, N, 3) and unit normals (T, N, 3): rest normals (V, 3) turned by the blended linear part.

    Repeated calls on one character should hold a ``BlendSkinner`` instead (it builds its matrices once).
    """
    return BlendSkinner(character, rest_normals, vertex_ids).vertices_and_normals(positions, world_rotations)
