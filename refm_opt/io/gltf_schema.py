"""glTF 2.0 JSON checked against the parts of the spec the reader uses, before any of it is used.

``checked_document(raw, path)`` takes the parsed JSON and returns a copy
holding only what the reader needs (asset, scenes, nodes, meshes,
accessors, buffer views, buffers, skins, animations), every value of the
type the spec gives and every index in range (indices must be integers:
JSON ``3.0`` or ``"3"`` or a negative number are refused, never coerced or
counted from the end), no index listed twice where the spec wants unique
items (scene roots, children, skin joints), node rotations unit quaternions
within the Khronos validator's tolerance (then normalised) and the asset's
version 2.x. Anything else (materials, textures, extensions) is
dropped, so the object model built from the copy meets no value it cannot
use. Errors are ``InputError`` naming the file and the field, e.g.
``field nodes[3].mesh``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from refm_opt.errors import InputError

COMPONENT_TYPES = (5120, 5121, 5122, 5123, 5125, 5126)
INDEX_COMPONENT_TYPES = (5121, 5123, 5125)
ACCESSOR_TYPES = ("SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4")
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
UNIT_QUATERNION_TOLERANCE = 0.00769  # |length - 1| the Khronos glTF-Validator accepts (quantisation error)
_ATTRIBUTE_PREFIXES = ("POSITION", "NORMAL", "JOINTS_", "WEIGHTS_")


class _Checker:
    def __init__(self, raw: dict, path: Path):
        self.path = path
        self.counts = {key: len(raw[key]) if isinstance(raw.get(key), list) else 0
                       for key in ("scenes", "nodes", "meshes", "accessors", "bufferViews", "buffers", "skins")}

    def fail(self, where: str, message: str) -> InputError:
        return InputError(message, self.path, f"field {where}")

    def obj(self, value: Any, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected an object, found {type(value).__name__}")
        return value

    def array(self, value: Any, where: str) -> list:
        if not isinstance(value, list):
            raise self.fail(where, f"expected an array, found {type(value).__name__}")
        return value

    def integer(self, value: Any, where: str, low: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"expected an integer, found {value!r}")
        if value < low:
            raise self.fail(where, f"must be at least {low}, found {value}")
        return value

    def index(self, value: Any, where: str, of: str) -> int:
        value = self.integer(value, where)
        if value >= self.counts[of]:
            raise self.fail(where, f"index {value} refers to {of}[{value}], but the file has {self.counts[of]}")
        return value

    def numbers(self, value: Any, where: str, n: int) -> list[float]:
        items = self.array(value, where)
        if len(items) != n:
            raise self.fail(where, f"expected {n} numbers, found {len(items)}")
        for k, x in enumerate(items):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.fail(f"{where}[{k}]", f"expected a finite number, found {x!r}")
        return [float(x) for x in items]

    def unit_quaternion(self, value: Any, where: str) -> list[float]:
        """Four numbers of length 1 within ``UNIT_QUATERNION_TOLERANCE``, normalised."""
        q = self.numbers(value, where, 4)
        length = math.sqrt(sum(x * x for x in q))
        if abs(length - 1.0) > UNIT_QUATERNION_TOLERANCE:
            raise self.fail(where, f"a rotation must be a unit quaternion, found one of length {length:.6g}")
        return [x / length for x in q]

    def distinct(self, items: list[int], where: str, of: str) -> list[int]:
        """Indices ``items`` into ``of``, refused where one repeats (the spec's ``uniqueItems``)."""
        first: dict = {}
        for k, x in enumerate(items):
            if x in first:
                raise self.fail(f"{where}[{k}]", f"{of}[{x}] is listed twice (also at {where}[{first[x]}])")
            first[x] = k
        return items

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, f"expected true or false, found {value!r}")
        return value

    def string(self, value: Any, where: str, allowed: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"expected a string, found {value!r}")
        if allowed is not None and value not in allowed:
            raise self.fail(where, f"{value!r} is not one of {', '.join(allowed)}")
        return value

    def fields(self, item: dict, where: str, spec: dict) -> dict:
        """The keys of ``item`` that ``spec`` (key -> (required, check(value, where))) names, checked."""
        out = {}
        for key, (required, check) in spec.items():
            if key not in item or item[key] is None:
                if required:
                    raise self.fail(f"{where}.{key}", "is required")
                continue
            out[key] = check(item[key], f"{where}.{key}")
        return out

    def each(self, raw: dict, key: str, check) -> list:
        if key not in raw:
            return []
        return [check(self.obj(v, f"{key}[{i}]"), f"{key}[{i}]") for i, v in enumerate(self.array(raw[key], key))]


def checked_document(raw: Any, path: str | Path) -> dict:
    """The checked, trimmed copy of a glTF JSON document (see the module notes)."""
    path = Path(path)
    c = _Checker(raw if isinstance(raw, dict) else {}, path)
    raw = c.obj(raw, "(top level)")
    idx = lambda of: (lambda v, w: c.index(v, w, of))  # noqa: E731
    indices = lambda of: (lambda v, w: c.distinct([c.index(x, f"{w}[{k}]", of) for k, x in enumerate(c.array(v, w))], w, of))  # noqa: E731
    nonneg = lambda v, w: c.integer(v, w)  # noqa: E731
    positive = lambda v, w: c.integer(v, w, 1)  # noqa: E731
    text = lambda v, w: c.string(v, w)  # noqa: E731
    vec = lambda n: (lambda v, w: c.numbers(v, w, n))  # noqa: E731

    def version(v, w):
        v = c.string(v, w)
        if v.split(".")[0] != "2":
            raise c.fail(w, f"glTF {v} is not supported (this reader reads glTF 2.x)")
        return v

    def attributes(v, w):
        out = {}
        for name, acc in c.obj(v, w).items():
            if name.startswith(_ATTRIBUTE_PREFIXES):
                out[name] = c.index(acc, f"{w}.{name}", "accessors")
        return out

    def primitive(p, w):
        return c.fields(p, w, {"attributes": (True, attributes), "indices": (False, idx("accessors")),
                               "mode": (False, lambda v, ww: _in_range(c, v, ww, 0, 6))})

    def mesh(m, w):
        out = c.fields(m, w, {"name": (False, text)})
        out["primitives"] = [primitive(c.obj(p, f"{w}.primitives[{k}]"), f"{w}.primitives[{k}]")
                             for k, p in enumerate(c.array(m.get("primitives", []), f"{w}.primitives"))]
        return out

    def sparse(s, w):
        s = c.obj(s, w)
        out = c.fields(s, w, {"count": (True, positive)})
        out["indices"] = c.fields(c.obj(s.get("indices"), f"{w}.indices"), f"{w}.indices", {
            "bufferView": (True, idx("bufferViews")), "byteOffset": (False, nonneg),
            "componentType": (True, lambda v, ww: _one_of(c, v, ww, INDEX_COMPONENT_TYPES))})
        out["values"] = c.fields(c.obj(s.get("values"), f"{w}.values"), f"{w}.values", {
            "bufferView": (True, idx("bufferViews")), "byteOffset": (False, nonneg)})
        return out

    doc = {"asset": c.fields(c.obj(raw.get("asset", {"version": "2.0"}), "asset"), "asset",
                             {"version": (True, version), "generator": (False, text)})}
    if "scene" in raw and raw["scene"] is not None:
        doc["scene"] = c.index(raw["scene"], "scene", "scenes")
    doc["scenes"] = c.each(raw, "scenes", lambda s, w: c.fields(s, w, {"name": (False, text), "nodes": (False, indices("nodes"))}))
    doc["nodes"] = c.each(raw, "nodes", lambda n, w: c.fields(n, w, {
        "name": (False, text), "children": (False, indices("nodes")), "mesh": (False, idx("meshes")),
        "skin": (False, idx("skins")), "translation": (False, vec(3)), "rotation": (False, c.unit_quaternion),
        "scale": (False, vec(3)), "matrix": (False, vec(16))}))
    doc["meshes"] = c.each(raw, "meshes", mesh)
    doc["accessors"] = c.each(raw, "accessors", lambda a, w: c.fields(a, w, {
        "bufferView": (False, idx("bufferViews")), "byteOffset": (False, nonneg),
        "componentType": (True, lambda v, ww: _one_of(c, v, ww, COMPONENT_TYPES)), "normalized": (False, c.boolean),
        "count": (True, nonneg), "type": (True, lambda v, ww: c.string(v, ww, ACCESSOR_TYPES)), "sparse": (False, sparse)}))
    doc["bufferViews"] = c.each(raw, "bufferViews", lambda b, w: c.fields(b, w, {
        "buffer": (True, idx("buffers")), "byteOffset": (False, nonneg), "byteLength": (True, nonneg),
        "byteStride": (False, lambda v, ww: _in_range(c, v, ww, 4, 252)), "target": (False, nonneg)}))
    doc["buffers"] = c.each(raw, "buffers", lambda b, w: c.fields(b, w, {"uri": (False, text), "byteLength": (True, nonneg)}))
    doc["skins"] = c.each(raw, "skins", lambda s, w: c.fields(s, w, {
        "name": (False, text), "joints": (True, indices("nodes")), "inverseBindMatrices": (False, idx("accessors")),
        "skeleton": (False, idx("nodes"))}))

    def animation(a, w):
        out = c.fields(a, w, {"name": (False, text)})
        samplers = c.array(a.get("samplers", []), f"{w}.samplers")
        out["samplers"] = [c.fields(c.obj(s, f"{w}.samplers[{k}]"), f"{w}.samplers[{k}]", {
            "input": (True, idx("accessors")), "output": (True, idx("accessors")),
            "interpolation": (False, lambda v, ww: c.string(v, ww, INTERPOLATIONS))}) for k, s in enumerate(samplers)]
        out["channels"] = []
        for k, ch in enumerate(c.array(a.get("channels", []), f"{w}.channels")):
            cw = f"{w}.channels[{k}]"
            ch = c.obj(ch, cw)
            sampler = c.integer(ch.get("sampler"), f"{cw}.sampler")
            if sampler >= len(samplers):
                raise c.fail(f"{cw}.sampler", f"index {sampler} refers to a sampler this animation does not have ({len(samplers)})")
            target = c.fields(c.obj(ch.get("target"), f"{cw}.target"), f"{cw}.target",
                              {"node": (False, idx("nodes")), "path": (True, text)})
            out["channels"].append({"sampler": sampler, "target": target})
        return out

    doc["animations"] = c.each(raw, "animations", animation)
    return doc


def _one_of(c: _Checker, value: Any, where: str, allowed: tuple[int, ...]) -> int:
    value = c.integer(value, where)
    if value not in allowed:
        raise c.fail(where, f"{value} is not one of {', '.join(map(str, allowed))}")
    return value


def _in_range(c: _Checker, value: Any, where: str, low: int, high: int) -> int:
    value = c.integer(value, where, low)
    if value > high:
        raise c.fail(where, f"must be at most {high}, found {value}")
    return value
