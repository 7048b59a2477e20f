"""GLB writer: a character (or a bare skeleton) with an optional animation.

The file holds one node per joint with its rest local transform, one skinned
mesh (positions, normals, ``JOINTS_0`` as unsigned shorts, ``WEIGHTS_0``,
32-bit indices, a plain material), a skin whose inverse bind matrices are the
inverted rest world transforms, and one animation with a rotation channel
per joint and translation channels for the root (and for joints whose
translations move). Sampling is LINEAR at the motion's frame times.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
from pygltflib import GLTF2

from refm_opt import quaternion as quat
from refm_opt.io.atomic import atomic_write_bytes
from refm_opt.skeleton import Character, Motion, Skeleton
from refm_opt.skinning import vertex_normals

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class _BinaryBuilder:
    """Accumulates 4-byte aligned buffer views and accessors."""

    def __init__(self, doc: GLTF2):
        self.doc = doc
        self.chunks: list[bytes] = []
        self.length = 0

    def add(self, array: np.ndarray, component: int, kind: str, target: int | None = None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        pad = (-self.length) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.length += pad
        view = pygltflib.BufferView(buffer=0, byteOffset=self.length, byteLength=len(data), target=target)
        self.chunks.append(data)
        self.length += len(data)
        self.doc.bufferViews.append(view)
        count = array.shape[0]
        acc = pygltflib.Accessor(bufferView=len(self.doc.bufferViews) - 1, componentType=component, count=count, type=kind)
        if minmax:
            flat = array.reshape(count, -1)
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def _matrix(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat.to_matrix(q)
    m[:3, 3] = t
    return m


def gltf_document(
    skeleton: Skeleton,
    character: Character | None = None,
    motion: Motion | None = None,
    animation_name: str = "retargeted",
) -> tuple[GLTF2, bytes]:
    """Build the glTF document and its binary chunk (see the module notes)."""
    if character is not None and character.skeleton is not skeleton:
        if character.skeleton.names != skeleton.names:
            raise ValueError("character skeleton and skeleton differ")
    if motion is not None:
        motion.check_skeleton(skeleton)
    doc = GLTF2(asset=pygltflib.Asset(version="2.0", generator="refm"))
    doc.scene = 0
    binb = _BinaryBuilder(doc)
    J = skeleton.num_joints
    for j in range(J):
        node = pygltflib.Node(
            name=skeleton.names[j],
            translation=[float(x) for x in skeleton.offsets[j]],
            rotation=[float(x) for x in quat.to_xyzw(skeleton.rest_rotations[j])],
        )
        node.children = [int(c) for c in skeleton.children[j]]
        doc.nodes.append(node)
    scene_nodes = [0]
    # The skin is written even without a mesh, so readers find the skeleton.
    rest_pos, rest_rot = skeleton.rest_world
    ibm = np.stack([np.linalg.inv(_matrix(rest_pos[j], rest_rot[j])) for j in range(J)])
    ibm_acc = binb.add(ibm.transpose(0, 2, 1).reshape(J, 16).astype(np.float32), _FLOAT, "MAT4")
    doc.skins.append(pygltflib.Skin(name="skin", joints=list(range(J)), inverseBindMatrices=ibm_acc, skeleton=0))
    if character is not None:
        v = character.vertices.astype(np.float32)
        k = character.skin_joints.shape[1]
        joints4 = np.zeros((character.num_vertices, 4), np.uint16)
        weights4 = np.zeros((character.num_vertices, 4), np.float32)
        keep = min(k, 4)
        order = np.argsort(-character.skin_weights, axis=1)[:, :keep]
        joints4[:, :keep] = np.take_along_axis(character.skin_joints, order, 1)
        w = np.take_along_axis(character.skin_weights, order, 1)
        weights4[:, :keep] = w / w.sum(axis=1, keepdims=True)
        attrs = pygltflib.Attributes(
            POSITION=binb.add(v, _FLOAT, "VEC3", _ARRAY_BUFFER, minmax=True),
            NORMAL=binb.add(vertex_normals(character.vertices, character.faces).astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER),
            JOINTS_0=binb.add(joints4, _USHORT, "VEC4", _ARRAY_BUFFER),
            WEIGHTS_0=binb.add(weights4, _FLOAT, "VEC4", _ARRAY_BUFFER),
        )
        indices = binb.add(character.faces.reshape(-1, 1).astype(np.uint32), _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER)
        doc.materials.append(pygltflib.Material(
            name="skin", doubleSided=False,
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[0.8, 0.62, 0.5, 1.0],
                                                                metallicFactor=0.0, roughnessFactor=0.7),
        ))
        doc.meshes.append(pygltflib.Mesh(name=character.name, primitives=[
            pygltflib.Primitive(attributes=attrs, indices=indices, material=0, mode=4)
        ]))
        doc.nodes.append(pygltflib.Node(name=character.name, mesh=0, skin=0))
        scene_nodes.append(len(doc.nodes) - 1)
    doc.scenes.append(pygltflib.Scene(name="scene", nodes=scene_nodes))
    if motion is not None:
        _add_animation(doc, binb, skeleton, motion, animation_name)
    blob = binb.blob()
    doc.buffers.append(pygltflib.Buffer(byteLength=len(blob)))
    return doc, blob


def _add_animation(doc: GLTF2, binb: _BinaryBuilder, skeleton: Skeleton, motion: Motion, name: str) -> None:
    T = motion.num_frames
    times = (np.arange(T) / motion.fps).astype(np.float32).reshape(T, 1)
    t_acc = binb.add(times, _FLOAT, "SCALAR", minmax=True)
    anim = pygltflib.Animation(name=name, samplers=[], channels=[])
    rot = quat.sign_continuity(motion.rotations, axis=0)
    for j in range(skeleton.num_joints):
        if skeleton.is_end[j]:
            continue
        out = binb.add(quat.to_xyzw(rot[:, j]).astype(np.float32), _FLOAT, "VEC4")
        anim.samplers.append(pygltflib.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1, target=pygltflib.AnimationChannelTarget(node=j, path="rotation")))
    translations = {0: motion.root_translation}
    if motion.joint_translations is not None:
        moved = np.any(np.abs(motion.joint_translations - skeleton.offsets[None]) > 1e-9, axis=(0, 2))
        translations.update({int(j): motion.joint_translations[:, j] for j in np.flatnonzero(moved) if j > 0})
    for j, tr in translations.items():
        out = binb.add(np.asarray(tr, np.float32), _FLOAT, "VEC3")
        anim.samplers.append(pygltflib.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1, target=pygltflib.AnimationChannelTarget(node=j, path="translation")))
    doc.animations.append(anim)


def glb_bytes(skeleton: Skeleton, character: Character | None = None, motion: Motion | None = None) -> bytes:
    """The GLB file content for a skeleton, optional skinned character and optional motion."""
    doc, blob = gltf_document(skeleton, character, motion)
    doc.set_binary_blob(blob)
    return b"".join(doc.save_to_bytes())


def write_glb(path: str | Path, skeleton: Skeleton, character: Character | None = None, motion: Motion | None = None) -> None:
    """Write a GLB file atomically (see ``gltf_document``)."""
    atomic_write_bytes(path, glb_bytes(skeleton, character, motion))
