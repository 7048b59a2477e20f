"""glTF 2.0 / GLB reader: skinned characters and skeletal animations.

Choices made here:

- The skeleton is the primary skin's joints (the skin of the mesh with the
  most vertices), plus any non-joint node that sits between two joints, plus
  the lowest common ancestor when the joints form several trees. Joints are
  ordered depth first, parents before children.
- The rest pose is the **bind pose** given by the inverse bind matrices, so
  the stored mesh is exactly the rest mesh. Scale in the bind matrices is
  removed from rotations (positions stay in world units, metres by the spec).
- All triangle primitives of all meshes are merged. Primitives skinned to the
  primary skin keep their weights (``JOINTS_0/1``, ``WEIGHTS_0/1``, top 4,
  renormalised); rigid meshes under a joint node are bound to that joint;
  other unskinned meshes are skipped (and logged).
- Animations: rotation and translation channels of joint nodes, ``LINEAR``
  (slerp for rotations), ``STEP`` and ``CUBICSPLINE`` (Hermite), sampled at
  ``fps`` (default: the keyframe rate, snapped to an integer within 0.01).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib

from refm_opt import quaternion as quat
from refm_opt.errors import InputError, NoAnimationError, NoSkinnedMeshError
from refm_opt.io.bind_pose import decompose_matrices, local_from_world
from refm_opt.io.gltf_buffers import BufferReader, load_document
from refm_opt.io.gltf_nodes import decompose, node_local_matrix, node_parents, node_world_matrices, skeleton_nodes
from refm_opt.io.gltf_schema import UNIT_QUATERNION_TOLERANCE
from refm_opt.io.merged_mesh import MergedMesh, rigid_binding
from refm_opt.io.skin_weights import mesh_skin
from refm_opt.skeleton import Character, Motion, Skeleton

log = logging.getLogger(__name__)
UBYTE, USHORT, UINT, FLOAT = 5121, 5123, 5125, 5126


@dataclass(frozen=True)
class GltfRig:
    """The skeleton of a glTF file and how it maps to the file's nodes.

    Attributes
    ----------
    skeleton : Skeleton (bind pose, metres).
    nodes : (J,) int, the node index of every joint.
    root_parent_world : (4, 4) float, world transform of the root joint's parent node (identity if none).
    parent_scale : (J, 3) float, world scale of each joint's parent node (converts node-local translations).
    """

    skeleton: Skeleton
    nodes: np.ndarray
    root_parent_world: np.ndarray
    parent_scale: np.ndarray


def _primary_skin(doc: pygltflib.GLTF2, reader: BufferReader) -> int:
    best, best_count = None, -1
    for node in doc.nodes:
        if node.mesh is None or node.skin is None:
            continue
        count = 0
        for prim in doc.meshes[node.mesh].primitives:
            if prim.attributes.POSITION is not None:
                count += doc.accessors[prim.attributes.POSITION].count
        if count > best_count:
            best, best_count = node.skin, count
    if best is None:
        if doc.skins:
            return 0
        raise InputError("the file has no skin (no skinned mesh and no skeleton)", reader.path)
    return best


def _rig(doc: pygltflib.GLTF2, reader: BufferReader, skin_index: int) -> GltfRig:
    path = reader.path
    if not 0 <= skin_index < len(doc.skins):
        raise InputError(f"skin {skin_index} does not exist", path)
    skin = doc.skins[skin_index]
    if not skin.joints:
        raise InputError(f"skin {skin_index} has no joints", path)
    parent = node_parents(doc, path)
    world = node_world_matrices(doc, parent)
    skin_joints = list(skin.joints)
    root, order = skeleton_nodes(doc, skin_joints, parent, f"skin {skin_index}", path)
    bind_of = _joint_binds(doc, reader, skin_index, world)
    index = {n: i for i, n in enumerate(order)}
    J = len(order)
    parents = -np.ones(J, dtype=np.int64)
    bind_world = np.empty((J, 4, 4))
    for i, n in enumerate(order):
        if i > 0:
            parents[i] = index[int(parent[n])]
        if n in bind_of:
            bind_world[i] = bind_of[n]
        elif i == 0:
            bind_world[i] = world[n]
        else:
            bind_world[i] = bind_world[parents[i]] @ node_local_matrix(doc.nodes[n])
    offsets, rest = local_from_world(parents, *decompose_matrices(bind_world))
    names = _unique_names(doc, order)
    root_parent = np.eye(4) if parent[root] == -1 else world[int(parent[root])]
    parent_scale = np.ones((J, 3))
    for i, n in enumerate(order):
        if parent[n] != -1:
            parent_scale[i] = np.linalg.norm(world[int(parent[n])][:3, :3], axis=0)
    skeleton = Skeleton(tuple(names), parents, offsets, rest)
    return GltfRig(skeleton, np.array(order), root_parent, parent_scale)


def _joint_binds(doc: pygltflib.GLTF2, reader: BufferReader, skin_index: int, world: np.ndarray) -> dict[int, np.ndarray]:
    """Node -> bind-pose world matrix (4, 4) of each joint of skin ``skin_index``: the inverse of its inverse bind
    matrix, or its rest world matrix when the skin has none."""
    path, skin = reader.path, doc.skins[skin_index]
    skin_joints = list(skin.joints)
    ibm = None
    if skin.inverseBindMatrices is not None:
        ibm = reader.accessor(skin.inverseBindMatrices, "inverse bind matrices", ("MAT4",), (FLOAT,))
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
        if ibm.shape[0] != len(skin_joints):
            raise InputError(f"skin {skin_index} has {len(skin_joints)} joints but {ibm.shape[0]} bind matrices", path)
    bind_of = {}
    for i, node_id in enumerate(skin_joints):
        if ibm is None:
            bind_of[node_id] = world[node_id]
        else:
            try:
                bind_of[node_id] = np.linalg.inv(ibm[i])
            except np.linalg.LinAlgError:
                raise InputError(f"bind matrix of joint {doc.nodes[node_id].name!r} is singular", path) from None
    return bind_of


def _unique_names(doc: pygltflib.GLTF2, order: list[int]) -> list[str]:
    """Joint names of the nodes ``order``: the node's name (``nodeN`` if unnamed), ``.2``, ``.3``... on repeats."""
    names = []
    used: set[str] = set()
    for n in order:
        name = doc.nodes[n].name or f"node{n}"
        base, k = name, 1
        while name in used:
            k += 1
            name = f"{base}.{k}"
        used.add(name)
        names.append(name)
    return names


def _triangles(prim: pygltflib.Primitive, reader: BufferReader, count: int, what: str) -> np.ndarray | None:
    mode = 4 if prim.mode is None else prim.mode
    idx = (
        reader.accessor(prim.indices, f"{what} indices", ("SCALAR",), (UBYTE, USHORT, UINT))[:, 0].astype(np.int64)
        if prim.indices is not None else np.arange(count)
    )
    if idx.size and (idx.min() < 0 or idx.max() >= count):
        raise InputError(f"{what}: vertex index {int(idx.max())} out of range 0..{count - 1}", reader.path)
    if mode == 4:
        if idx.size % 3:
            raise InputError(f"{what}: triangle index count {idx.size} is not a multiple of 3", reader.path)
        return idx.reshape(-1, 3)
    if mode == 5:  # strip
        tris = np.stack((idx[:-2], idx[1:-1], idx[2:]), axis=1)
        tris[1::2] = tris[1::2][:, [1, 0, 2]]
        return tris
    if mode == 6:  # fan
        return np.stack((np.full(idx.size - 2, idx[0]), idx[1:-1], idx[2:]), axis=1)
    return None  # points and lines carry no surface


def _skin_attributes(prim: pygltflib.Primitive, reader: BufferReader, what: str) -> tuple[np.ndarray, np.ndarray]:
    attrs = prim.attributes
    joint_sets, weight_sets = [], []
    for k in range(4):
        j_acc = getattr(attrs, f"JOINTS_{k}", None)
        w_acc = getattr(attrs, f"WEIGHTS_{k}", None)
        if j_acc is None or w_acc is None:
            break
        joint_sets.append(reader.accessor(j_acc, f"{what} JOINTS_{k}", ("VEC4",), (UBYTE, USHORT)).astype(np.int64))
        weight_sets.append(reader.accessor(w_acc, f"{what} WEIGHTS_{k}", ("VEC4",), (FLOAT, UBYTE, USHORT)))
        if joint_sets[-1].shape[0] != weight_sets[-1].shape[0]:
            raise InputError(f"{what}: JOINTS_{k} has {joint_sets[-1].shape[0]} vertices, WEIGHTS_{k} "
                             f"{weight_sets[-1].shape[0]}", reader.path, f"field attributes.WEIGHTS_{k}")
    if not joint_sets:
        raise InputError(f"{what}: a skinned primitive needs both JOINTS_0 and WEIGHTS_0", reader.path,
                         "field attributes.WEIGHTS_0")
    return np.concatenate(joint_sets, axis=1), np.concatenate(weight_sets, axis=1)


def read_gltf_character(path: str | Path) -> Character:
    """Read a skinned character from a ``.gltf``/``.glb`` file (see the module notes).

    Raises
    ------
    InputError for malformed or truncated files, a file without skin or
    without triangles, or non-finite data.
    """
    path = Path(path)
    doc = load_document(path)
    reader = BufferReader(doc, path)
    skin_index = _primary_skin(doc, reader)
    rig = _rig(doc, reader, skin_index)
    skeleton = rig.skeleton
    node_to_joint = {int(n): i for i, n in enumerate(rig.nodes)}
    parent = node_parents(doc, path)
    world = node_world_matrices(doc, parent)
    merged = MergedMesh()
    skinned_any = False
    for node_id, node in enumerate(doc.nodes):
        if node.mesh is None:
            continue
        if not 0 <= node.mesh < len(doc.meshes):
            raise InputError(f"node {node_id} refers to mesh {node.mesh}, which does not exist", path)
        k = node_id
        while k != -1 and k not in node_to_joint:
            k = int(parent[k])
        if node.skin is None and k == -1:
            log.info("%s: skipping unskinned mesh node %r (not under the skeleton)", path, node.name)
            continue
        node_joint = 0 if k == -1 else node_to_joint[k]  # the joint the mesh node hangs from (the root if none)
        skin_map = None
        if node.skin is not None:
            joints_here = doc.skins[node.skin].joints
            missing = [j for j in joints_here if j not in node_to_joint]
            if missing:
                log.info("%s: skipping mesh node %r skinned to joints outside the primary skin", path, node.name)
                continue
            skin_map = np.array([node_to_joint[j] for j in joints_here], dtype=np.int64)
        for p, prim in enumerate(doc.meshes[node.mesh].primitives):
            what = f"mesh {doc.meshes[node.mesh].name or node.mesh!r} primitive {p}"
            if prim.attributes.POSITION is None:
                continue
            pos = reader.accessor(prim.attributes.POSITION, f"{what} POSITION", ("VEC3",), (FLOAT,))
            tris = _triangles(prim, reader, pos.shape[0], what)
            if tris is None:
                continue
            if skin_map is not None:
                if getattr(prim.attributes, "JOINTS_0", None) is None:
                    raise InputError(f"{what} is on a skinned node but has no JOINTS_0/WEIGHTS_0", path)
                jl, wl = _skin_attributes(prim, reader, what)
                if jl.shape[0] != pos.shape[0]:
                    raise InputError(f"{what}: {pos.shape[0]} positions but {jl.shape[0]} skin weights", path,
                                     "field attributes.JOINTS_0")
                if jl.size and jl.max() >= skin_map.size:
                    v = int(np.argmax(jl.max(axis=1)))
                    raise InputError(f"{what}: joint index {int(jl.max())} out of range of its skin ({skin_map.size} joints)",
                                     path, f"vertex {v}")
                jl = skin_map[jl]
                skinned_any = True
            else:
                pos = pos @ world[node_id][:3, :3].T + world[node_id][:3, 3]
                jl, wl = rigid_binding(pos.shape[0], node_joint)
            merged.add(pos, tris, *mesh_skin(jl, wl, node_joint, skeleton.names[node_joint], what, path))
    if not skinned_any:
        raise NoSkinnedMeshError("the file has no skinned mesh (a character needs a skin)", path)
    return merged.character(path.stem, skeleton)


def read_gltf_skeleton(path: str | Path) -> GltfRig:
    """The skeleton of a glTF file's primary skin (see the module notes)."""
    path = Path(path)
    doc = load_document(path)
    reader = BufferReader(doc, path)
    return _rig(doc, reader, _primary_skin(doc, reader))


def _sample_channel(times: np.ndarray, values: np.ndarray, interp: str, at: np.ndarray, is_rotation: bool) -> np.ndarray:
    """Sample keyframes ``values`` (K, C) at times ``at`` (T,) with glTF interpolation ``interp``."""
    cubic = interp == "CUBICSPLINE"
    if cubic:
        values = values.reshape(times.size, 3, -1)
        in_tan, vals, out_tan = values[:, 0], values[:, 1], values[:, 2]
    else:
        vals = values
    if is_rotation:
        vals = quat.from_xyzw(vals)
    if times.size == 1:
        out = np.repeat(vals[:1], at.size, axis=0)
        return quat.normalize(out) if is_rotation else out
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, times.size - 2)
    t0, t1 = times[k], times[k + 1]
    u = np.clip((at - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
    if interp == "STEP":
        out = np.where((u >= 1.0)[:, None], vals[k + 1], vals[k])
    elif cubic:
        dt = (t1 - t0)[:, None]
        m0 = out_tan[k] * dt
        m1 = in_tan[k + 1] * dt
        if is_rotation:
            m0, m1 = quat.from_xyzw(m0), quat.from_xyzw(m1)
        u2, u3 = (u * u)[:, None], (u * u * u)[:, None]
        uu = u[:, None]
        out = (2 * u3 - 3 * u2 + 1) * vals[k] + (u3 - 2 * u2 + uu) * m0 + (-2 * u3 + 3 * u2) * vals[k + 1] + (u3 - u2) * m1
    elif is_rotation:
        out = quat.slerp(vals[k], vals[k + 1], u)
    else:
        out = vals[k] + u[:, None] * (vals[k + 1] - vals[k])
    return quat.normalize(out) if is_rotation else out


def _animation(doc: pygltflib.GLTF2, animation: int | str, path: Path) -> pygltflib.Animation:
    """The animation of ``doc`` named ``animation``, or at that index (a digit string is an index)."""
    if isinstance(animation, str) and not animation.isdigit():
        names = [a.name for a in doc.animations]
        if animation not in names:
            raise InputError(f"no animation named {animation!r}; the file has {names}", path)
        return doc.animations[names.index(animation)]
    a = int(animation)
    if not 0 <= a < len(doc.animations):
        raise InputError(f"animation {a} does not exist; the file has {len(doc.animations)}", path)
    return doc.animations[a]


def _joint_tracks(anim: pygltflib.Animation, reader: BufferReader, node_to_joint: dict[int, int]) -> list[tuple]:
    """``(joint, "rotation" | "translation", times (K,), values, interpolation)`` of every non-empty channel of
    ``anim`` on a skeleton joint (node -> joint index ``node_to_joint``); at least one."""
    path = reader.path
    tracks = []
    for c, ch in enumerate(anim.channels):
        if ch.target.node is None or ch.target.path not in ("rotation", "translation"):
            continue
        if ch.target.node not in node_to_joint:
            continue
        if not 0 <= ch.sampler < len(anim.samplers):
            raise InputError(f"animation channel {c} refers to sampler {ch.sampler}, which does not exist", path)
        smp = anim.samplers[ch.sampler]
        times = reader.accessor(smp.input, f"animation channel {c} times", ("SCALAR",), (FLOAT,))[:, 0]
        values = reader.accessor(smp.output, f"animation channel {c} values",
                                 ("VEC4",) if ch.target.path == "rotation" else ("VEC3",))
        interp = smp.interpolation or "LINEAR"
        per_key = 3 if interp == "CUBICSPLINE" else 1
        if values.shape[0] != times.size * per_key:
            raise InputError(f"animation channel {c}: {times.size} times but {values.shape[0]} values", path)
        if times.size == 0:
            continue
        if np.any(np.diff(times) < 0):
            raise InputError(f"animation channel {c}: keyframe times are not increasing", path)
        if ch.target.path == "rotation":
            _check_unit_keys(values[1::3] if interp == "CUBICSPLINE" else values, f"animation channel {c}", path)
        tracks.append((node_to_joint[ch.target.node], ch.target.path, times, values, interp))
    if not tracks:
        raise InputError("the animation has no rotation or translation channel on a skeleton joint", path)
    return tracks


def _check_unit_keys(keys: np.ndarray, what: str, path: Path) -> None:
    """Refuse rotation keyframes (K, 4) off unit length by more than the Khronos validator allows (a zero or
    corrupt key would otherwise be read as some other rotation); the sampler normalises the rest."""
    length = np.linalg.norm(keys, axis=1)
    bad = np.flatnonzero(np.abs(length - 1.0) > UNIT_QUATERNION_TOLERANCE)
    if bad.size:
        k = int(bad[0])
        raise InputError(f"{what}: rotation keyframe {k} is not a unit quaternion (length {length[k]:.6g})", path)


def _rest_locals(doc: pygltflib.GLTF2, rig: GltfRig) -> tuple[np.ndarray, np.ndarray]:
    """Rest local rotations (J, 4) and translations (J, 3) of the rig's nodes, as the file gives them."""
    J = rig.skeleton.num_joints
    rest_local_rot = np.empty((J, 4))
    rest_local_tr = np.empty((J, 3))
    for i, n in enumerate(rig.nodes):
        node = doc.nodes[int(n)]
        rest_local_rot[i] = quat.from_xyzw(np.array(node.rotation if node.rotation is not None else [0, 0, 0, 1], float))
        rest_local_tr[i] = node.translation if node.translation is not None else [0, 0, 0]
        if node.matrix is not None:
            t, r, _ = decompose(node_local_matrix(node))
            rest_local_rot[i], rest_local_tr[i] = r, t
    return rest_local_rot, rest_local_tr


def read_gltf_motion(
    path: str | Path, animation: int | str = 0, fps: float | None = None
) -> tuple[GltfRig, Motion]:
    """Read one animation of a glTF file as a ``Motion`` on its skeleton.

    Parameters
    ----------
    path : ``.gltf`` or ``.glb``.
    animation : index or name of the animation.
    fps : sampling rate; default the keyframe rate (snapped to an integer
        within 0.01 fps), or 30 for a single keyframe.

    Returns
    -------
    (GltfRig, Motion) with T = floor(duration * fps) + 1 frames.
    """
    path = Path(path)
    doc = load_document(path)
    reader = BufferReader(doc, path)
    rig = _rig(doc, reader, _primary_skin(doc, reader))
    if not doc.animations:
        raise NoAnimationError("the file has no animation", path)
    anim = _animation(doc, animation, path)
    tracks = _joint_tracks(anim, reader, {int(n): i for i, n in enumerate(rig.nodes)})
    t_all = np.unique(np.concatenate([times for _, _, times, _, _ in tracks]))
    start, end = float(t_all[0]), float(t_all[-1])
    if fps is None:
        steps = np.diff(t_all)
        steps = steps[steps > 1e-6]
        fps = 30.0 if steps.size == 0 else 1.0 / float(np.median(steps))
        fps = float(round(fps)) if abs(fps - round(fps)) < 0.01 else fps
    if not fps > 0:
        raise InputError(f"fps must be positive, got {fps}", path)
    T = int(np.floor((end - start) * fps + 1e-3)) + 1  # float32 key times
    at = start + np.arange(T) / fps

    skel = rig.skeleton
    J = skel.num_joints
    rest_local_rot, rest_local_tr = _rest_locals(doc, rig)
    rot = np.broadcast_to(quat.normalize(rest_local_rot), (T, J, 4)).copy()
    tr = np.broadcast_to(rest_local_tr, (T, J, 3)).copy()
    for j, kind, times, values, interp in tracks:
        sampled = _sample_channel(times, values, interp, at, kind == "rotation")
        if kind == "rotation":
            rot[:, j] = sampled
        else:
            tr[:, j] = sampled
    tr = tr * rig.parent_scale[None]
    # The root joint's parent node may be a non-joint (e.g. an armature with a unit scale or axis change).
    A = rig.root_parent_world
    _, a_rot, a_scale = decompose(A)
    root_tr = (tr[:, 0] / rig.parent_scale[0]) @ A[:3, :3].T + A[:3, 3]
    rot[:, 0] = quat.multiply(a_rot, rot[:, 0])
    joint_tr = None
    moved = np.abs(tr[:, 1:] - skel.offsets[None, 1:]).max() if J > 1 else 0.0
    if moved > 1e-6 * max(1.0, float(np.abs(skel.offsets).max())):
        joint_tr = tr.copy()
        joint_tr[:, 0] = root_tr
    return rig, Motion(rot, root_tr, fps, joint_tr)
