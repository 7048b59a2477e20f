"""glTF 2.0 binary data: the GLB container, buffers and accessors (strided, normalised, sparse).

``pygltflib`` parses the JSON and the GLB container; this module turns
accessors into NumPy arrays, which that library leaves to the caller.
"""

from __future__ import annotations

import base64
import binascii
import json
import posixpath
import struct
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pygltflib

from refm_opt.errors import InputError
from refm_opt.io.gltf_schema import checked_document
from refm_opt.io.input_file import read_input_bytes

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942


def _glb_chunks(data: bytes, path: Path) -> tuple[bytes, bytes | None]:
    """The JSON and (optional) BIN chunks of a GLB container (spec section 4.4)."""
    if len(data) < 20:
        raise InputError(f"GLB header truncated ({len(data)} bytes)", path, "byte 0")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise InputError(f"GLB version {version} is not supported (glTF 2.0 only)", path, "byte 4")
    if length > len(data):
        raise InputError(f"GLB header declares {length} bytes, the file holds {len(data)} (truncated?)", path, "byte 8")
    chunks, offset = [], 12
    while offset + 8 <= length:
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            raise InputError(f"GLB chunk of {size} bytes runs past the end of the file (truncated?)", path, f"byte {offset}")
        chunks.append((kind, data[offset + 8: offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != _JSON_CHUNK:
        raise InputError("GLB has no JSON chunk first", path, "byte 12")
    binary = next((c for k, c in chunks[1:] if k == _BIN_CHUNK), None)
    return chunks[0][1], binary


def load_document(path: str | Path) -> pygltflib.GLTF2:
    """Parse a ``.gltf`` or ``.glb`` file, checked by ``gltf_schema`` first; ``InputError`` on malformed input."""
    path = Path(path)
    data = read_input_bytes(path)
    binary = None
    if data[:4] == _GLB_MAGIC:
        text, binary = _glb_chunks(data, path)
    else:
        text = data
    try:
        raw = json.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InputError(f"the glTF JSON is not UTF-8 ({exc.reason})", path, f"byte {exc.start}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not a glTF/GLB file: malformed JSON ({exc.msg})", path, f"line {exc.lineno}, column {exc.colno}") from None
    doc = pygltflib.GLTF2.from_json(json.dumps(checked_document(raw, path)))
    if binary is not None:
        doc.set_binary_blob(binary)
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
                data = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error):
                raise InputError(f"buffer {index}: malformed data URI", self.path, f"field buffers[{index}].uri") from None
        else:
            external = self._external_file(index, uri)
            try:
                data = read_input_bytes(external)
            except InputError as exc:
                raise InputError(f"buffer {index}: {uri!r} ({external}): {exc.detail}", self.path,
                                 f"field buffers[{index}].uri") from None
        if buf.byteLength is not None and len(data) < buf.byteLength:
            raise InputError(
                f"buffer {index} holds {len(data)} bytes, the file declares {buf.byteLength} (truncated?)", self.path
            )
        self._buffers[index] = data
        return data

    def _external_file(self, index: int, uri: str) -> Path:
        """The file a relative buffer URI names; absolute paths, schemes other than ``data:`` and paths that
        leave the glTF file's folder are refused."""
        where = f"field buffers[{index}].uri"
        name = unquote(uri)
        if urlparse(uri).scheme or name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
            raise InputError(f"buffer {index}: URI {uri!r} is not a relative path or a data: URI (refused)", self.path, where)
        normal = posixpath.normpath(name.replace("\\", "/"))
        if normal == ".." or normal.startswith("../"):
            raise InputError(f"buffer {index}: URI {uri!r} leaves the file's folder (refused)", self.path, where)
        return self.path.parent / normal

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

    def accessor(self, index: int, what: str = "accessor", types: tuple[str, ...] | None = None,
                 components: tuple[int, ...] | None = None) -> np.ndarray:
        """Accessor ``index`` as an array (count, components); normalised integers become floats in [0, 1] or [-1, 1].

        ``types`` and ``components``, when given, are the accessor types (``"VEC3"``...) and component types
        (5126...) the use allows; another is refused naming the accessor.
        """
        accs = self.doc.accessors
        if index is None or not 0 <= index < len(accs):
            raise InputError(f"{what}: accessor {index} does not exist", self.path)
        acc = accs[index]
        if acc.componentType not in COMPONENT_DTYPES or acc.type not in TYPE_SIZES:
            raise InputError(f"{what}: unsupported accessor type {acc.type}/{acc.componentType}", self.path)
        if (types is not None and acc.type not in types) or (components is not None and acc.componentType not in components):
            raise InputError(f"{what}: accessor {index} is {acc.type} of component type {acc.componentType}; expected "
                             f"{'/'.join(types or ('any',))} of {'/'.join(map(str, components or ('any',)))}", self.path,
                             f"field accessors[{index}]")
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
