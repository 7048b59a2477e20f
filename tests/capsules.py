"""Test shapes (not a test module): capsule bodies with known penetration, rest frames, arm poses."""

import numpy as np
import trimesh

from refm_opt import quaternion as quat
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.skeleton import Character


def capsule(radius: float, length: float, axis: int, centre, count: int = 32) -> trimesh.Trimesh:
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[count, count])
    if axis == 0:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    elif axis == 1:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    mesh.apply_translation(centre)
    return mesh


def inside_capsule(points, radius, a, b) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1) < radius


def body_with_arm(skeleton, depth: float, side: str = "Left"):
    """A torso capsule (Spine1) and one arm capsule (LeftArm or RightArm) pushed ``depth`` into it."""
    m = map_rig(skeleton)
    spine = skeleton.rest_world[0][m.rig_index("Spine1")]
    torso = capsule(0.15, 0.5, 1, spine)
    sign = 1.0 if side == "Left" else -1.0
    arm_centre = spine + np.array([sign * (0.15 + 0.2 - depth), 0.0, 0.0])
    arm = capsule(0.05, 0.3, 0, arm_centre)
    verts = np.concatenate([torso.vertices, arm.vertices])
    faces = np.concatenate([torso.faces, arm.faces + len(torso.vertices)])
    joints = np.zeros((len(verts), 1), np.int64)
    joints[: len(torso.vertices)] = m.rig_index("Spine1")
    joints[len(torso.vertices):] = m.rig_index(f"{side}Arm")
    ch = Character("capsules", skeleton, verts, faces, joints, np.ones((len(verts), 1)))
    a = arm_centre - np.array([0.15, 0, 0])
    b = arm_centre + np.array([0.15, 0, 0])
    expected = inside_capsule(arm.vertices, 0.15, spine - [0, 0.25, 0], spine + [0, 0.25, 0]).mean()
    return ch, m, float(expected), (a, b)


def rest_frames(skeleton, n=1):
    rot = np.broadcast_to(skeleton.rest_rotations, (n, skeleton.num_joints, 4))
    return forward_kinematics(skeleton, rot, np.broadcast_to(skeleton.offsets[0], (n, 3)))


def arm_poses(sk, m, angles):
    """(T, J, 4) rest rotations with the left arm turned by each of ``angles`` (radians) about +Z, and (T, 3) roots."""
    T = len(angles)
    rot = np.broadcast_to(sk.rest_rotations, (T, sk.num_joints, 4)).copy()
    arm = m.rig_index("LeftArm")
    for t, a in enumerate(angles):
        rot[t, arm] = quat.multiply(quat.from_axis_angle(np.array([0.0, 0, 1.0]), a), rot[t, arm])
    return rot, np.tile(sk.offsets[0], (T, 1))
