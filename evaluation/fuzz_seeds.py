"""Small, valid seed files for ``fuzz_readers``: a BVH clip and a skinned, animated glTF character.

Both are built here from a three-joint chain (no data files needed), so the fuzz test runs in a clone
without the shared data; the FBX seed is that chain written by Blender (a file the caller passes).
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.io.bvh import bvh_text
from refm_opt.io.fbx_read import read_fbx
from refm_opt.io.gltf_write import gltf_document
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.skeleton import Character, Motion, Skeleton


def _chain() -> tuple[Skeleton, Character, Motion]:
    skeleton = Skeleton(("Hips", "Spine", "Head"), [-1, 0, 1], [[0, 1, 0], [0, 0.3, 0], [0, 0.3, 0]], quat.identity((3,)))
    vertices = np.array([[-0.1, 0.9, 0], [0.1, 0.9, 0], [0, 1.3, 0.1], [0, 1.6, 0], [0.1, 1.6, 0.1]])
    faces = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4]])
    joints = np.array([[0, 1, 0, 0], [0, 1, 0, 0], [1, 2, 0, 0], [2, 0, 0, 0], [2, 1, 0, 0]])
    weights = np.array([[0.7, 0.3, 0, 0], [0.6, 0.4, 0, 0], [0.5, 0.5, 0, 0], [1.0, 0, 0, 0], [0.8, 0.2, 0, 0]])
    character = Character("chain", skeleton, vertices, faces, joints, weights)
    angles = np.linspace(0, 0.5, 4)
    rotations = np.stack([quat.from_axis_angle(np.array([1.0, 0, 0]), np.stack([angles * k for k in (0.2, 0.5, 1.0)], 1))])[0]
    motion = Motion(rotations, np.stack([angles * 0.1, np.ones(4), np.zeros(4)], 1), 30.0)
    return skeleton, character, motion


def write_seed_files(folder: Path, fbx_seed: Path | None = None) -> dict[str, Path]:
    """Write ``seed.bvh``, ``seed.gltf`` (buffers embedded as data: URIs) and, given ``fbx_seed`` (the chain as
    FBX, e.g. the repository's ``tests/data/blender/fbx/chain.fbx`` written by Blender), ``seed.fbx`` into
    ``folder``; name -> path."""
    skeleton, character, motion = _chain()
    bvh = folder / "seed.bvh"
    bvh.write_text(bvh_text(skeleton, motion, units="cm"))
    doc, blob = gltf_document(skeleton, character, motion)
    doc.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    gltf = folder / "seed.gltf"
    gltf.write_text(json.dumps(json.loads(doc.to_json()), indent=1))
    seeds = {"bvh": bvh, "gltf": gltf}
    if fbx_seed is not None:
        seeds["fbx"] = folder / "seed.fbx"
        seeds["fbx"].write_bytes(Path(fbx_seed).read_bytes())
    return seeds


def _read_character_and_clip(path: Path) -> None:
    load_target(path)
    load_clip(path)


# name -> (read function, whether JSON field changes apply)
READERS = {
    "bvh": (lambda path: load_clip(path), False),
    "gltf": (_read_character_and_clip, True),
    "fbx": (lambda path: read_fbx(path), False),  # the character and its take in one read
}
