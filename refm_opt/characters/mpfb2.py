"""Characters generated from the MakeHuman / MPFB2 CC0 assets.

Steps: apply macro shape targets to ``base.obj``; rebuild the Mixamo rig's
joints from the shaped vertices (bone heads and tails are means of joint
cubes or listed vertices); bone frames as Blender builds them from head,
tail and roll (local +Y along the bone); keep only the body mesh (helper
geometry dropped); normalise the skin weights to the top 4; add the end
joints (``HeadTop_End``, ``*Toe_End``, finger tips at the last bones'
tails) to reach the 65-joint canonical topology; put the lowest vertex on
the floor (y = 0). Units: MakeHuman decimetres become metres; Y up, the
character faces +Z.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.canonical import topology
from refm_opt.characters.macro import MacroSliders, target_weights
from refm_opt.errors import InputError
from refm_opt.io.skin_weights import top_k_weights
from refm_opt.skeleton import Character, Skeleton

DECIMETRE = 0.1
PREFIX = "mixamorig:"
# Blender (Z up, -Y forward) to MakeHuman/glTF (Y up, +Z forward) axes.
BLENDER_TO_YUP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])

PRESETS: dict[str, MacroSliders] = {
    "average": MacroSliders(),
    "child": MacroSliders(age=0.1875, gender=0.5, height=0.5),
    "toddler": MacroSliders(age=0.07, gender=0.5, weight=0.6),
    "slim_tall": MacroSliders(gender=0.35, weight=0.05, muscle=0.4, height=1.0, proportions=1.0),
    "heavy": MacroSliders(gender=0.7, weight=1.0, muscle=0.3, height=0.55),
    "muscular": MacroSliders(gender=1.0, muscle=1.0, weight=0.7, height=0.75),
    "elder": MacroSliders(age=1.0, gender=0.6, weight=0.65, height=0.3, muscle=0.3),
    "petite_female": MacroSliders(gender=0.0, height=0.1, weight=0.35),
}


@dataclass(frozen=True)
class Mpfb2Assets:
    """The parsed MPFB2 files that every character shares."""

    base_vertices: np.ndarray  # (V_all, 3) decimetres
    faces: np.ndarray  # (F, 3) triangles of the body
    body_count: int
    groups: dict[str, list[list[int]]]
    bones: dict[str, dict]
    weights: dict[str, list]
    root: Path


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if line.startswith("v "):
            verts.append(line[2:])
        elif line.startswith("f "):
            try:
                idx = [int(tok.split("/")[0]) - 1 for tok in line[2:].split()]
            except ValueError:
                raise InputError("malformed face", path, f"line {n}") from None
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    try:
        v = np.array(" ".join(verts).split(), dtype=float).reshape(-1, 3)
    except ValueError:
        raise InputError("malformed vertex line", path) from None
    return v, np.array(faces, dtype=np.int64)


@lru_cache(maxsize=2)
def load_assets(root: str) -> Mpfb2Assets:
    """Read ``base.obj``, the vertex groups and the Mixamo rig and weights from an ``mpfb2`` folder."""
    root_p = Path(root)
    needed = ["base.obj", "basemesh_vertex_groups.json", "rigs/rig.mixamo.json", "rigs/weights.mixamo.json",
              "targets/macrodetails/macro.json"]
    for rel in needed:
        if not (root_p / rel).is_file():
            raise InputError(f"missing MPFB2 file {rel!r} (is this the mpfb2 data folder?)", root_p)
    verts, faces = _read_obj(root_p / "base.obj")
    groups = json.loads((root_p / "basemesh_vertex_groups.json").read_text(encoding="utf-8"))
    body_ranges = groups["body"]
    if len(body_ranges) != 1 or body_ranges[0][0] != 0:
        raise InputError("vertex group 'body' must be one range starting at 0", root_p / "basemesh_vertex_groups.json")
    body_count = body_ranges[0][1] + 1
    faces = faces[np.all(faces < body_count, axis=1)]
    rig = json.loads((root_p / "rigs/rig.mixamo.json").read_text(encoding="utf-8"))
    weights = json.loads((root_p / "rigs/weights.mixamo.json").read_text(encoding="utf-8"))["weights"]
    return Mpfb2Assets(verts, faces, body_count, groups, rig["bones"], weights, root_p)


@lru_cache(maxsize=256)
def _read_target(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertex indices (N,) and offsets (N, 3), decimetres, of a ``.target.gz`` file."""
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        rows = [ln for ln in fh.read().splitlines() if ln.strip() and not ln.startswith("#")]
    try:
        data = np.array(" ".join(rows).split(), dtype=float).reshape(-1, 4)
    except ValueError:
        raise InputError("malformed target file (expected 'index dx dy dz' lines)", path) from None
    return data[:, 0].astype(np.int64), data[:, 1:]


def shaped_vertices(assets: Mpfb2Assets, sliders: MacroSliders) -> np.ndarray:
    """All base-mesh vertices (V_all, 3), decimetres, with the macro targets of ``sliders`` applied."""
    macro_dir = assets.root / "targets" / "macrodetails"
    v = assets.base_vertices.copy()
    for rel, w in target_weights(sliders, macro_dir).items():
        idx, off = _read_target(str(macro_dir / rel))
        if idx.size and idx.max() >= v.shape[0]:
            raise InputError(f"target vertex {int(idx.max())} out of range", macro_dir / rel)
        v[idx] += w * off
    return v


def _group_vertices(assets: Mpfb2Assets, name: str) -> np.ndarray:
    if name not in assets.groups:
        raise InputError(f"vertex group {name!r} not found", assets.root / "basemesh_vertex_groups.json")
    return np.concatenate([np.arange(a, b + 1) for a, b in assets.groups[name]])


def _bone_point(assets: Mpfb2Assets, spec: dict, verts: np.ndarray) -> np.ndarray:
    if spec["strategy"] == "CUBE":
        return verts[_group_vertices(assets, spec["cube_name"])].mean(axis=0)
    if spec["strategy"] == "MEAN":
        return verts[np.array(spec["vertex_indices"])].mean(axis=0)
    raise InputError(f"unsupported bone strategy {spec['strategy']!r}", assets.root / "rigs/rig.mixamo.json")


def _blender_bone_rotation(head: np.ndarray, tail: np.ndarray, roll: float) -> np.ndarray:
    """World rotation (4,) in Y-up axes of a Blender bone from head, tail (Y-up, any unit) and roll (rad)."""
    axis_b = BLENDER_TO_YUP.T @ (tail - head)
    swing = quat.between_vectors(np.array([0.0, 1.0, 0.0]), axis_b, fallback_axis=np.array([0.0, 0.0, 1.0]))
    r_b = quat.to_matrix(quat.multiply(swing, quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), roll)))
    return quat.from_matrix(BLENDER_TO_YUP @ r_b)


def build_character(assets: Mpfb2Assets, sliders: MacroSliders, name: str) -> Character:
    """A skinned 65-joint character with the body shaped by ``sliders`` (see the module notes)."""
    verts = shaped_vertices(assets, sliders)
    topo = topology()
    heads, tails, rots = {}, {}, {}
    for bone, spec in assets.bones.items():
        canon = bone.split(":", 1)[-1]
        heads[canon] = _bone_point(assets, spec["head"], verts)
        tails[canon] = _bone_point(assets, spec["tail"], verts)
        rots[canon] = _blender_bone_rotation(heads[canon], tails[canon], float(spec.get("roll", 0.0)))
    pos = np.zeros((len(topo), 3))
    wrot = np.zeros((len(topo), 4))
    for c, canon in enumerate(topo.names):
        if canon in heads:
            pos[c], wrot[c] = heads[canon], rots[canon]
        else:  # an end joint: at its parent bone's tail, oriented like the parent
            parent = topo.names[topo.parents[c]]
            if parent not in tails:
                raise InputError(f"rig has no bone {parent!r} for end joint {canon!r}", assets.root / "rigs/rig.mixamo.json")
            pos[c], wrot[c] = tails[parent], rots[parent]
    body = verts[: assets.body_count] * DECIMETRE
    pos = pos * DECIMETRE
    floor = body[:, 1].min()
    body[:, 1] -= floor
    pos[:, 1] -= floor
    par = topo.parents
    offsets = pos.copy()
    rest = wrot.copy()
    offsets[1:] = quat.rotate(quat.conjugate(wrot[par[1:]]), pos[1:] - pos[par[1:]])
    rest[1:] = quat.multiply(quat.conjugate(wrot[par[1:]]), wrot[1:])
    is_end = np.array([g == "end" or n.endswith("4") for n, g in zip(topo.names, topo.groups)])
    skeleton = Skeleton(tuple(PREFIX + n for n in topo.names), par, offsets, rest, is_end)

    V = assets.body_count
    rows, cols, vals = [], [], []
    for bone, pairs in assets.weights.items():
        c = topo.index[bone.split(":", 1)[-1]]
        arr = np.asarray(pairs, dtype=float).reshape(-1, 2)
        keep = arr[:, 0] < V
        rows.append(arr[keep, 0].astype(np.int64))
        cols.append(np.full(int(keep.sum()), c))
        vals.append(arr[keep, 1])
    r, cidx, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    per_vertex = np.bincount(r, minlength=V)
    K = int(per_vertex.max())
    order = np.argsort(r, kind="stable")
    r, cidx, w = r[order], cidx[order], w[order]
    slot = np.arange(r.size) - np.repeat(np.cumsum(per_vertex) - per_vertex, per_vertex)
    dense_j = np.zeros((V, K), np.int64)
    dense_w = np.zeros((V, K))
    dense_j[r, slot] = cidx
    dense_w[r, slot] = w
    sj, sw = top_k_weights(dense_j, dense_w, 4)
    unbound = sw.sum(axis=1) == 0
    if np.any(unbound):
        d = np.linalg.norm(body[unbound, None] - pos[None], axis=-1)
        sj[unbound, 0] = np.argmin(d, axis=1)
        sw[unbound] = [1.0, 0, 0, 0]
    return Character(name, skeleton, body, assets.faces, sj, sw)


def preset_character(mpfb2_dir: str | Path, preset: str) -> Character:
    """The character of a named preset (``PRESETS``) from an ``mpfb2`` data folder."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    return build_character(load_assets(str(Path(mpfb2_dir).resolve())), PRESETS[preset], preset)
