"""glTF 2.0 binary data: buffers, accessors (strided, normalised, sparse) and node transforms.

``pygltflib`` parses the JSON and the GLB container; this module turns
accessors into NumPy arrays, which that library leaves to the caller.
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pygltflib

from refm_opt import quaternion as quat
from refm_opt.errors import InputError

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def load_document(path: str | Path) -> pygltflib.GLTF2:
    """Parse a ``.gltf`` or ``.glb`` file, raising ``InputError`` on malformed input."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    try:
        doc = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises many types on malformed input
        raise InputError(f"not a readable glTF/GLB file ({type(exc).__name__}: {exc})", path) from None
    if doc is None:
        raise InputError("not a readable glTF/GLB file", path)
    return doc


class BufferReader:
    """Decodes the accessors of one glTF document.

    Parameters
    ----------
    doc : parsed document.
    path : the file it came from (for external ``.bin`` URIs and messages).
    """

    def __init__(self, doc: pygltflib.GLTF2, path: str | Path):
        self.doc = doc
        self.path = Path(path)
        self._buffers: dict[int, bytes] = {}

    def buffer(self, index: int) -> bytes:
        """Bytes of buffer ``index``."""
        if index in self._buffers:
            return self._buffers[index]
        if not 0 <= index < len(self.doc.buffers):
            raise InputError(f"buffer {index} does not exist", self.path)
        buf = self.doc.buffers[index]
        uri = buf.uri
        if uri is None:
            data = self.doc.binary_blob()
            if data is None:
                raise InputError(f"buffer {index} has no URI and the file has no binary chunk", self.path)
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1])
            except Exception:
                raise InputError(f"buffer {index}: malformed data URI", self.path) from None
        else:
            from urllib.parse import unquote

            bin_path = self.path.parent / unquote(uri)
            try:
                data = bin_path.read_bytes()
            except OSError as exc:
                raise InputError(f"buffer {index}: cannot read {uri!r} ({exc.strerror})", self.path) from None
        if buf.byteLength is not None and len(data) < buf.byteLength:
            raise InputError(
                f"buffer {index} holds {len(data)} bytes, the file declares {buf.byteLength} (truncated?)", self.path
            )
        self._buffers[index] = data
        return data

    def _view_array(self, view_index: int, byte_offset: int, dtype, ncomp: int, count: int, what: str) -> np.ndarray:
        views = self.doc.bufferViews
        if not 0 <= view_index < len(views):
            raise InputError(f"{what}: bufferView {view_index} does not exist", self.path)
        view = views[view_index]
        data = self.buffer(view.buffer)
        itemsize = np.dtype(dtype).itemsize
        elem = itemsize * ncomp
        stride = view.byteStride or elem
        start = (view.byteOffset or 0) + byte_offset
        needed = start + stride * (count - 1) + elem if count else start
        view_end = (view.byteOffset or 0) + view.byteLength
        if needed > min(len(data), view_end):
            raise InputError(f"{what} reads past the end of its buffer (truncated file?)", self.path)
        if count == 0:
            return np.zeros((0, ncomp), dtype)
        raw = np.frombuffer(data, dtype=np.uint8, count=needed - start, offset=start)
        if stride == elem:
            return raw[: count * elem].view(dtype).reshape(count, ncomp).copy()
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp).copy()

    def accessor(self, index: int, what: str = "accessor") -> np.ndarray:
        """Accessor ``index`` as an array (count, components); normalised integers become floats in [0, 1] or [-1, 1]."""
        accs = self.doc.accessors
        if index is None or not 0 <= index < len(accs):
            raise InputError(f"{what}: accessor {index} does not exist", self.path)
        acc = accs[index]
        if acc.componentType not in COMPONENT_DTYPES or acc.type not in TYPE_SIZES:
            raise InputError(f"{what}: unsupported accessor type {acc.type}/{acc.componentType}", self.path)
        dtype = COMPONENT_DTYPES[acc.componentType]
        ncomp = TYPE_SIZES[acc.type]
        what = f"{what} (accessor {index})"
        if acc.bufferView is not None:
            out = self._view_array(acc.bufferView, acc.byteOffset or 0, dtype, ncomp, acc.count, what)
        else:
            out = np.zeros((acc.count, ncomp), dtype)
        if acc.sparse is not None and acc.sparse.count:
            sp = acc.sparse
            idx_dtype = COMPONENT_DTYPES[sp.indices.componentType]
            idx = self._view_array(sp.indices.bufferView, sp.indices.byteOffset or 0, idx_dtype, 1, sp.count, what)[:, 0]
            vals = self._view_array(sp.values.bufferView, sp.values.byteOffset or 0, dtype, ncomp, sp.count, what)
            if idx.size and idx.max() >= acc.count:
                raise InputError(f"{what}: sparse index {int(idx.max())} out of range", self.path)
            out = out.copy()
            out[idx] = vals
        if acc.normalized and np.issubdtype(dtype, np.integer):
            info = np.iinfo(dtype)
            out = np.maximum(out.astype(np.float64) / info.max, -1.0)
        elif np.issubdtype(dtype, np.floating):
            out = out.astype(np.float64)
            if not np.isfinite(out).all():
                row = int(np.argmax(~np.isfinite(out).all(axis=1)))
                raise InputError(f"{what}: element {row} is not finite", self.path)
        return out


def node_local_matrix(node: pygltflib.Node) -> np.ndarray:
    """Local 4x4 transform of a node (its ``matrix`` or T * R * S)."""
    if node.matrix is not None and len(node.matrix) == 16:
        return np.array(node.matrix, dtype=float).reshape(4, 4).T  # column-major in the file
    m = np.eye(4)
    r = quat.from_xyzw(np.array(node.rotation if node.rotation is not None else [0, 0, 0, 1], float))
    s = np.array(node.scale if node.scale is not None else [1, 1, 1], float)
    m[:3, :3] = quat.to_matrix(quat.normalize(r)) * s[None, :]
    m[:3, 3] = node.translation if node.translation is not None else [0, 0, 0]
    return m


def node_parents(doc: pygltflib.GLTF2, path: str | Path) -> np.ndarray:
    """Parent node index per node (-1 for scene roots); raises ``InputError`` on cycles or shared children."""
    n = len(doc.nodes)
    parent = -np.ones(n, dtype=np.int64)
    for i, node in enumerate(doc.nodes):
        for c in node.children or []:
            if not 0 <= c < n:
                raise InputError(f"node {i} ({node.name!r}) lists child {c}, which does not exist", path)
            if parent[c] != -1:
                raise InputError(f"node {c} ({doc.nodes[c].name!r}) has two parents", path)
            parent[c] = i
    for i in range(n):
        seen, k = 0, i
        while k != -1:
            k = parent[k]
            seen += 1
            if seen > n:
                raise InputError(f"node hierarchy has a cycle through node {i} ({doc.nodes[i].name!r})", path)
    return parent


def node_world_matrices(doc: pygltflib.GLTF2, parent: np.ndarray) -> np.ndarray:
    """World 4x4 matrices (N, 4, 4) of all nodes in their rest transforms."""
    n = len(doc.nodes)
    local = np.stack([node_local_matrix(nd) for nd in doc.nodes]) if n else np.zeros((0, 4, 4))
    world = np.full((n, 4, 4), np.nan)

    def solve(i: int) -> np.ndarray:
        if np.isnan(world[i, 0, 0]):
            world[i] = local[i] if parent[i] == -1 else solve(int(parent[i])) @ local[i]
        return world[i]

    for i in range(n):
        solve(i)
    return world


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation (3,), rotation quaternion (4,) and per-axis scale (3,) of an affine 4x4 matrix."""
    t = m[:3, 3].copy()
    a = m[:3, :3]
    u, s, vt = np.linalg.svd(a)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    scale = np.linalg.norm(a, axis=0)
    return t, quat.from_matrix(r), scale
