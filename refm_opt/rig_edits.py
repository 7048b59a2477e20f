"""Edits of a rest skeleton: bones scaled, joints removed, a joint's rest turned in world space.

These make the other bodies production rigs have from any rig (the encoder's
training bodies in ``learned.body_variants``, the alignment rigs in
``evaluation.rig_variants``). Each returns a new ``Skeleton``; rest world
positions change only as the edit says:

- ``with_bone_scales(skeleton, factors)``: joint ``j``'s offset (the bone
  from its parent) times ``factors[j]``; everything below moves with it.
- ``without_joints(skeleton, drop)``: the dropped joints removed, each child
  hung from its nearest kept ancestor with the offset and rest rotation
  composed, so every kept joint keeps its rest world position and frame.
- ``with_world_turn(skeleton, joint, turn)``: ``joint``'s rest world
  rotation turned by ``turn`` (w, x, y, z) about the joint; the parent and
  the offsets stay, so the subtree swings about the joint.
- ``with_arms_below_horizontal(skeleton, mapping, degrees)``: both upper
  arms (``LeftArm``, ``RightArm``) turned in the vertical plane of the arm
  until the upper arm points ``degrees`` below horizontal (negative: above).
"""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.canonical import SIDES
from refm_opt.errors import InputError
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Skeleton

DOWN = np.array([0.0, -1.0, 0.0])


def with_bone_scales(skeleton: Skeleton, factors: np.ndarray) -> Skeleton:
    """``skeleton`` with offset ``j`` times ``factors[j]`` (J,); the root's offset is its place and is kept."""
    factors = np.asarray(factors, dtype=float).reshape(-1)
    if factors.shape != (skeleton.num_joints,) or not np.all(np.isfinite(factors)) or np.any(factors <= 0):
        raise InputError(f"bone scales must be {skeleton.num_joints} positive finite factors")
    offsets = skeleton.offsets * factors[:, None]
    offsets[0] = skeleton.offsets[0]
    return Skeleton(skeleton.names, skeleton.parents, offsets, skeleton.rest_rotations, skeleton.is_end)


def without_joints(skeleton: Skeleton, drop: set[int] | list[int]) -> Skeleton:
    """``skeleton`` without the joints ``drop`` (not the root); kept joints keep their rest world pose."""
    drop = {int(j) for j in drop}
    if 0 in drop:
        raise InputError(f"the root {skeleton.names[0]!r} cannot be removed")
    keep = [j for j in range(skeleton.num_joints) if j not in drop]
    new_index = {j: k for k, j in enumerate(keep)}
    pos, world = skeleton.rest_world
    parents, offsets, rest = [], [], []
    for j in keep:
        p = int(skeleton.parents[j])
        while p in drop:
            p = int(skeleton.parents[p])
        if p < 0:
            parents.append(-1)
            offsets.append(skeleton.offsets[j])
            rest.append(skeleton.rest_rotations[j])
            continue
        parents.append(new_index[p])
        inv = quat.conjugate(world[p])
        offsets.append(quat.rotate(inv, pos[j] - pos[p]))
        rest.append(quat.multiply(inv, world[j]))
    return Skeleton(tuple(skeleton.names[j] for j in keep), np.array(parents), np.array(offsets), np.array(rest),
                    skeleton.is_end[keep])


def with_world_turn(skeleton: Skeleton, joint: int, turn: np.ndarray) -> Skeleton:
    """``skeleton`` with ``joint``'s rest world rotation premultiplied by ``turn`` (4,), w, x, y, z."""
    _, world = skeleton.rest_world
    rest = skeleton.rest_rotations.copy()
    p = int(skeleton.parents[joint])
    parent_world = world[p] if p >= 0 else np.array([1.0, 0.0, 0.0, 0.0])
    rest[joint] = quat.multiply(quat.conjugate(parent_world), quat.multiply(np.asarray(turn, float), world[joint]))
    return Skeleton(skeleton.names, skeleton.parents, skeleton.offsets, rest, skeleton.is_end)


def with_arms_below_horizontal(skeleton: Skeleton, mapping: RigMapping, degrees: float) -> Skeleton:
    """``skeleton`` with both upper arms ``degrees`` below horizontal (module notes)."""
    out = skeleton
    for side in SIDES:
        pos, _ = out.rest_world
        arm, elbow = mapping.rig_index(f"{side}Arm"), mapping.rig_index(f"{side}ForeArm")
        direction = pos[elbow] - pos[arm]
        below = np.degrees(np.arcsin(np.clip(np.dot(direction, DOWN) / np.linalg.norm(direction), -1.0, 1.0)))
        axis = np.cross(direction, DOWN)
        out = with_world_turn(out, arm, quat.from_axis_angle(axis / np.linalg.norm(axis), np.deg2rad(degrees - below)))
    return out
