"""FBX reader (``ufbx``): skinned characters and skeletal animations.

Choices made here:

- ufbx converts the file to metres, Y up, right-handed (+Z front) as it
  loads (``target_unit_meters=1``, ``target_axes``; the conversion sits on
  the scene's root node), and compensates non-standard scale inheritance
  (``inherit_mode_handling=COMPENSATE``), so world matrices compose as
  ``parent_world @ local`` and pre/post rotations, pivots and scaling
  offsets are inside each node's evaluated local transform.
- The skeleton: every bone node and every node a skin cluster binds, plus
  non-bone nodes between two of them, below their common ancestor; parents
  before children (the order of the file's nodes). A ``root`` bone above the
  hips stays in the skeleton (the mapping skips it).
- The rest pose is the **bind pose** of the skin clusters (``bind_to_world``),
  not the nodes' default transforms; a joint no cluster binds takes its
  parent's bind pose times its own default local transform. Scale is removed
  from rotations (positions stay world, metres).
- Meshes: every mesh a node holds is merged. Skinned meshes take their
  vertices to world through their first cluster at bind time
  (``bind_to_world @ geometry_to_bone``; the cluster's ``geometry_to_world``
  read 0.18 m off on Blender's files); an unskinned mesh under a joint is
  bound rigidly to it; others are skipped. Polygons are fanned into
  triangles. Weights follow ``refm_opt.io.skin_weights``.
- Animations: one animation stack (``animation``: index or name), sampled at
  the file's frame rate (or ``fps``) from the stack's start to its end; world
  transforms per frame are composed from the nodes' evaluated local ones and
  turned into local rotations on the bind-pose skeleton. Joints whose local
  translations move (beyond 1e-6 of the skeleton's size) keep them.

Living with ufbx 0.0.5's Python binding (each rule found by a crash of the
interpreter; the C library itself is not at fault as far as seen):

- Each load happens in a fresh child process (``refm_opt.processes``; one
  load for the meshes, another for the take), which copies everything into
  NumPy, sends it back and ends with ``os._exit`` without releasing its
  scene. Releasing scenes crashed about one read of a skinned file in 200
  (neither disabling nor forcing the cyclic collector helped); a second load
  in one process crashed up to one read in three (a corrupted heap, seen in
  later NumPy calls); evaluating the take of a scene whose meshes were read
  crashed. One load per process: 0 crashes in 300 reads. A load that
  crashes its child is tried by a fresh one ``CRASH_RETRIES`` times; a file
  that crashes every try is an ``InputError`` naming it, and the caller
  never goes down with it.
- Elements are held in local names while their properties are read (two
  properties read through two fresh temporaries of one element,
  ``stacks[0].time_begin`` then ``stacks[0].time_end``, crashed), and no
  element ``NodeList`` is read (``Node.children``, ``Mesh.instances``):
  children come from the parent links, meshes from their nodes.
"""

from __future__ import annotations

import logging
import os
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.errors import InputError
from refm_opt.io.bind_pose import decompose_matrices, local_from_world
from refm_opt.io.fbx_records import locate_problem
from refm_opt.io.input_file import check_input_file, read_input_bytes
from refm_opt.io.merged_mesh import MergedMesh, rigid_binding
from refm_opt.io.skin_weights import mesh_skin
from refm_opt.processes import worker_context
from refm_opt.skeleton import Character, Motion, Skeleton, check_fps

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FbxFile:
    """What an FBX file holds, copied out of the scene.

    Attributes
    ----------
    skeleton : Skeleton (bind pose, metres, Y up).
    character : Character or None (no skinned mesh).
    motion : Motion or None (no animation stack, or none asked for).
    animations : tuple of str, the names of the file's animation stacks.
    unit_m : float, metres per file unit as the file declared it. up_axis : str, the file's up axis ("+Y", "+Z"...).
    fps : float, the file's frame rate.
    """

    skeleton: Skeleton
    character: Character | None
    motion: Motion | None
    animations: tuple[str, ...]
    unit_m: float
    up_axis: str
    fps: float


def _matrix(m, path: Path, what: str) -> np.ndarray:
    """A ufbx ``Matrix`` (four column ``Vec3``: x, y, z axes and translation) as a 4x4 array; ``what`` names it."""
    out = np.eye(4)
    out[:3, :4] = np.array([tuple(m.c0), tuple(m.c1), tuple(m.c2), tuple(m.c3)], dtype=float).T
    if not np.isfinite(out).all():
        raise InputError("transform is not finite", path, what)
    return out


def _trs(t) -> np.ndarray:
    """A ufbx ``Transform`` (translation, rotation xyzw, scale) as a 4x4 array."""
    m = np.eye(4)
    q = quat.normalize(quat.from_xyzw(np.array(tuple(t.rotation), dtype=float)))
    m[:3, :3] = quat.to_matrix(q) * np.array(tuple(t.scale), dtype=float)[None, :]
    m[:3, 3] = tuple(t.translation)
    return m


def _load(path: Path):
    import ufbx

    axes = ufbx.CoordinateAxes(right=ufbx.CoordinateAxis.POSITIVE_X, up=ufbx.CoordinateAxis.POSITIVE_Y,
                               front=ufbx.CoordinateAxis.POSITIVE_Z)
    try:
        return ufbx.load_file(str(path), target_axes=axes, target_unit_meters=1.0,
                              space_conversion=ufbx.SpaceConversion.TRANSFORM_ROOT,
                              inherit_mode_handling=ufbx.InheritModeHandling.COMPENSATE,
                              load_external_files=False, ignore_embedded=True)
    except ufbx.UfbxError as exc:
        problem = locate_problem(read_input_bytes(path))
        place, what = problem or ("record structure intact", "ufbx refused its content")
        raise InputError(f"not a readable FBX file: {what} (ufbx: {exc})", path, place) from None


def _parents(nodes: list) -> dict[int, int]:
    """Node id -> parent node id (-1 for the scene root)."""
    out = {}
    for node in nodes:
        parent = node.parent  # one temporary per element property (module notes)
        out[node.typed_id] = -1 if parent is None else parent.typed_id
    return out


def _joint_nodes(nodes: list, parent: dict[int, int], cluster_bones: set[int], path: Path) -> list[int]:
    """Node ids of the skeleton (see the module notes)."""
    members = {n.typed_id for n in nodes if n.bone is not None} | cluster_bones
    if not members:
        raise InputError("the file has no skeleton (no bone and no skin cluster)", path)
    chains = []
    for m in members:
        k, chain = parent[m], []
        while k != -1 and k not in members:
            chain.append(k)
            k = parent[k]
        chains.append((m, k, chain))
    tops = [m for m, k, _ in chains if k == -1]
    for _, k, chain in chains:
        if k != -1:
            members.update(chain)
    if len(tops) > 1:
        ancestry = []
        for t in tops:
            a, k = [], parent[t]
            while k != -1:
                a.append(k)
                k = parent[k]
            ancestry.append(a)
        common = [k for k in ancestry[0] if all(k in a for a in ancestry[1:])]
        lca = common[0] if common else None
        if lca is None or nodes[lca].is_root:
            # Separate trees under the scene root: keep the tree with the most joints (others are props).
            sizes = {t: 0 for t in tops}
            for m in members:
                k = m
                while k not in sizes:
                    k = parent[k]
                sizes[k] += 1
            keep = max(tops, key=lambda t: sizes[t])
            log.info("%s: %d separate joint trees; keeping the one under %r", path, len(tops), nodes[keep].name)
            kept = set()
            for m in members:
                k = m
                while k not in sizes:
                    k = parent[k]
                if k == keep:
                    kept.add(m)
            members = kept
        else:
            for t in tops:
                k = parent[t]
                while k != lca:
                    members.add(k)
                    k = parent[k]
            members.add(lca)
    return sorted(members)


def _order(parent: dict[int, int], members: list[int]) -> list[int]:
    """``members`` depth-first from their root, children in file order (``parent``: node id -> parent id or -1).

    Children come from the parent links: iterating ``Node.children`` of every node crashed ufbx 0.0.5.
    """
    member_set = set(members)
    kids: dict[int, list[int]] = {}
    for i in members:
        kids.setdefault(parent[i], []).append(i)
    roots = [i for i in members if parent[i] not in member_set]
    assert len(roots) == 1, roots  # _joint_nodes closes the set under a single top
    order, stack = [], roots
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(sorted(kids.get(i, []))))
    return order


def read_fbx(path: str | Path, animation: int | str | None = 0, fps: float | None = None,
             with_mesh: bool = True) -> FbxFile:
    """Read an FBX file (see the module notes).

    Parameters
    ----------
    path : ``.fbx`` (binary or ASCII).
    animation : index or name of the animation stack; None reads no animation.
    fps : sampling rate; default the file's frame rate.
    with_mesh : read the skinned meshes (False: the skeleton and motion only).

    Raises
    ------
    InputError naming the file for unreadable files, a file without skeleton, an unknown animation, or bad weights.
    """
    path = check_input_file(path)
    # Meshes and the take come from two loads in two children: reading both from one process crashed (notes).
    character, stack_names, motion = None, (), None
    if with_mesh or animation is None:
        skeleton, character, _, _, info = _in_child_process(path, _read_load, {"with_mesh": with_mesh})
    if animation is not None:
        skeleton, _, stack_names, motion, info = _in_child_process(path, _read_load, {"animation": animation, "fps": fps})
    return FbxFile(skeleton, character, motion, stack_names, *info)


def _read_load(path: Path, what: dict, keep: list):
    """``_extract``'s result for ``what`` and the scene info, from one load; the scene goes into ``keep``."""
    keep.append(_load(path))
    return (*_extract(keep[-1], path, **what), _scene_info(keep[-1]))


CRASH_RETRIES = 2  # a file whose reading crashed its child is read again by a fresh child this many times


def _in_child_process(path: Path, read, *args):
    """``read(path, *args, keep)`` in a fresh child process (forked where the platform can) that sends the arrays
    back and ends without releasing a ufbx object; a file that crashes every child is an ``InputError`` naming it."""
    import ufbx  # noqa: F401  imported here once, so that forked children start with it loaded

    ctx = worker_context()
    for attempt in range(CRASH_RETRIES + 1):
        receive, send = ctx.Pipe(duplex=False)
        child = ctx.Process(target=_child_main, args=(send, path, read, args), daemon=True)
        child.start()
        send.close()
        try:
            kind, payload = receive.recv()
            break
        except EOFError:
            log.info("%s: the FBX reader child crashed (attempt %d)", path, attempt + 1)
        finally:
            receive.close()
            child.join()
    else:
        problem = locate_problem(read_input_bytes(path))
        raise InputError(f"the FBX reader (ufbx) crashed on this file {CRASH_RETRIES + 1} times "
                         f"(exit status {child.exitcode})", path, "record structure intact" if problem is None else problem[0])
    if kind == "input_error":
        raise InputError(*payload)
    if kind == "bug":
        raise RuntimeError(f"FBX reader failed on {path}:\n{payload}")
    return payload


def _child_main(send, path: Path, read, args: tuple) -> None:
    scenes: list = []  # never released: the process ends first
    try:
        result = ("ok", read(path, *args, scenes))
    except InputError as exc:
        result = ("input_error", (exc.detail, exc.path, exc.where))
    except BaseException:  # a bug, not bad input: its traceback goes to the caller, which raises it
        result = ("bug", traceback.format_exc())
    send.send(result)
    send.close()
    os._exit(0)  # no teardown: releasing ufbx 0.0.5's objects is what crashed


def _scene_info(scene) -> tuple[float, str, float]:
    """Metres per file unit, the file's up axis and its frame rate."""
    settings = scene.settings
    up = {0: "+X", 1: "-X", 2: "+Y", 3: "-Y", 4: "+Z", 5: "-Z"}.get(int(settings.original_axis_up), "?")
    return float(settings.original_unit_meters), up, float(settings.frames_per_second)


def _extract(scene, path: Path, with_mesh: bool = False, animation: int | str | None = None, fps: float | None = None):
    """(skeleton, character or None, animation names, motion or None) from one loaded scene: meshes or animation."""
    nodes = list(scene.nodes)
    clusters = list(scene.skin_clusters)
    bind_of: dict[int, np.ndarray] = {}
    for cl in clusters:
        bone = cl.bone_node
        if bone is not None and bone.typed_id not in bind_of:
            bind_of[bone.typed_id] = _matrix(cl.bind_to_world, path, f"node {bone.name!r} (bind pose)")
    parent = _parents(nodes)
    order = _order(parent, _joint_nodes(nodes, parent, set(bind_of), path))
    index = {n: j for j, n in enumerate(order)}
    J = len(order)
    parents = np.array([-1] + [index[parent[n]] for n in order[1:]], dtype=np.int64)
    bind_world = np.empty((J, 4, 4))
    for j, n in enumerate(order):
        node = nodes[n]
        if n in bind_of:
            bind_world[j] = bind_of[n]
        elif j == 0:
            bind_world[j] = _matrix(node.node_to_world, path, f"node {node.name!r}")
        else:
            bind_world[j] = bind_world[parents[j]] @ _matrix(node.node_to_parent, path, f"node {node.name!r}")
    offsets, rest = local_from_world(parents, *decompose_matrices(bind_world))
    names, used = [], set()
    for n in order:
        name, k = nodes[n].name or f"node{n}", 1
        base = name
        while name in used:
            k += 1
            name = f"{base}.{k}"
        used.add(name)
        names.append(name)
    skeleton = Skeleton(tuple(names), parents, offsets, rest)
    character = _character(nodes, parent, skeleton, index, path) if with_mesh else None
    if animation is None:
        return skeleton, character, (), None
    stacks = list(scene.anim_stacks)
    stack_names = tuple(st.name for st in stacks)
    if not stacks:
        return skeleton, character, stack_names, None
    fps = fps or float(scene.settings.frames_per_second)
    return skeleton, character, stack_names, _motion(nodes, parent, order, parents, skeleton, stacks, stack_names, animation,
                                                     fps, path)


def _character(nodes: list, parent: dict[int, int], skeleton: Skeleton, index: dict[int, int], path: Path) -> Character | None:
    merged, skinned_any = MergedMesh(), False
    done: set[int] = set()
    for node in nodes:  # meshes through their nodes: Mesh.instances (a NodeList) crashed ufbx 0.0.5
        mesh = node.mesh
        if mesh is None or mesh.typed_id in done:
            continue
        done.add(mesh.typed_id)
        what = f"mesh {mesh.name or node.name!r}"
        k = node.typed_id
        while k != -1 and k not in index:
            k = parent[k]
        node_joint = 0 if k == -1 else index[k]
        deformers = list(mesh.skin_deformers)
        if not deformers and k == -1:
            log.info("%s: skipping unskinned mesh %s (not under the skeleton)", path, what)
            continue
        pos = np.array([tuple(v) for v in mesh.vertices], dtype=float).reshape(-1, 3)
        if pos.shape[0] == 0:
            log.info("%s: skipping %s without vertices", path, what)
            continue
        if not np.isfinite(pos).all():
            raise InputError(f"{what}: vertex {int(np.argmax(~np.isfinite(pos).all(1)))} is not finite", path)
        vidx = np.array(list(mesh.vertex_indices), dtype=np.int64)
        face_list = np.array([tuple(f) for f in mesh.faces], dtype=np.int64).reshape(-1, 2)
        tris = [np.stack((vidx[b + np.zeros(n - 2, np.int64)], vidx[b + 1 + np.arange(n - 2)], vidx[b + 2 + np.arange(n - 2)]), 1)
                for b, n in face_list if n >= 3]
        tris = np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)
        if deformers:
            skin = deformers[0]
            skin_clusters = list(skin.clusters)
            if not skin_clusters:
                continue
            cl0 = skin_clusters[0]
            g2w = (_matrix(cl0.bind_to_world, path, f"{what} (bind pose)")  # geometry to world at bind time
                   @ _matrix(cl0.geometry_to_bone, path, f"{what} (bind pose)"))
            bones = [c.bone_node for c in skin_clusters]  # one temporary per element property (module notes)
            joint_of = np.array([-1 if b is None else index.get(b.typed_id, -1) for b in bones], dtype=np.int64)
            spans = np.array([(v.weight_begin, v.num_weights) for v in skin.vertices], dtype=np.int64).reshape(-1, 2)
            pairs = np.array([(w.cluster_index, w.weight) for w in skin.weights], dtype=float).reshape(-1, 2)
            if spans.shape[0] != pos.shape[0]:
                raise InputError(f"{what}: {pos.shape[0]} vertices but skin data for {spans.shape[0]}", path)
            if not np.isfinite(pairs[:, 1]).all():
                raise InputError(f"{what}: a skin weight is not finite", path, f"vertex {_vertex_of(spans, pairs)}")
            width = max(1, int(spans[:, 1].max(initial=0)))
            jl = np.zeros((pos.shape[0], width), np.int64)
            wl = np.zeros((pos.shape[0], width))
            for slot in range(width):
                has = spans[:, 1] > slot
                rows = spans[has, 0] + slot
                cj = joint_of[pairs[rows, 0].astype(np.int64)]
                jl[has, slot] = np.maximum(cj, 0)
                wl[has, slot] = np.where(cj >= 0, pairs[rows, 1], 0.0)
            skinned_any = True
        else:
            g2w = _matrix(node.geometry_to_world, path, f"node {node.name!r}")
            jl, wl = rigid_binding(pos.shape[0], node_joint)
        merged.add(pos @ g2w[:3, :3].T + g2w[:3, 3], tris, *mesh_skin(jl, wl, node_joint, skeleton.names[node_joint], what, path))
    return merged.character(path.stem, skeleton) if skinned_any else None


def _vertex_of(spans: np.ndarray, pairs: np.ndarray) -> int:
    bad = int(np.argmax(~np.isfinite(pairs[:, 1])))
    return int(np.searchsorted(spans[:, 0], bad, side="right") - 1)


def _motion(nodes: list, parent: dict[int, int], order: list[int], parents: np.ndarray, skeleton: Skeleton,
            stacks: list, stack_names: tuple, animation: int | str, fps: float, path: Path) -> Motion:
    if isinstance(animation, str) and not animation.isdigit():
        if animation not in stack_names:
            raise InputError(f"no animation named {animation!r}; the file has {list(stack_names)}", path, "--animation")
        a = stack_names.index(animation)
    else:
        a = int(animation)
        if not 0 <= a < len(stacks):
            raise InputError(f"animation {a} does not exist; the file has {len(stacks)}", path, "--animation")
    stack = stacks[a]
    anim = stack.anim
    begin, end = float(anim.time_begin), float(anim.time_end)
    take = f"animation {stack_names[a]!r}"
    fps = check_fps(fps, path, "frame rate")
    if not (np.isfinite(begin) and np.isfinite(end) and end >= begin):
        raise InputError(f"the take runs from {begin} s to {end} s", path, take)
    T = int(np.floor((end - begin) * fps + 1e-3)) + 1
    times = begin + np.arange(T) / fps
    # Every node from the scene root down to the joints, parents first.
    chain: list[int] = []
    seen: set[int] = set()
    for n in order:
        up, k = [], n
        while k != -1 and k not in seen:
            up.append(k)
            k = parent[k]
        seen.update(up)
        chain.extend(reversed(up))
    world = {}
    for i in chain:
        node = nodes[i]
        local = np.stack([_trs(node.evaluate_transform(anim, float(t))) for t in times])
        with np.errstate(over="ignore", invalid="ignore"):  # non-finite results are refused just below
            world[i] = local if parent[i] == -1 else world[parent[i]] @ local
        if not np.isfinite(world[i]).all():
            t = int(np.argmax(~np.isfinite(world[i]).all(axis=(1, 2))))
            raise InputError(f"node {node.name!r}: transform is not finite", path, f"{take}, frame {t}")
    joint_world = np.stack([world[n] for n in order], axis=1)  # (T, J, 4, 4)
    pos, rot = decompose_matrices(joint_world)
    tr, local_rot = local_from_world(parents, pos, rot)
    root_tr = tr[:, 0]
    scale = max(float(np.abs(skeleton.offsets).max()), 1e-9)
    moved = np.abs(tr[:, 1:] - skeleton.offsets[None, 1:]).max() if skeleton.num_joints > 1 else 0.0
    joint_tr = tr if moved > 1e-6 * scale else None
    return Motion(quat.sign_continuity(local_rot, axis=0), root_tr, fps, joint_tr)
