"""Forward kinematics over a parents array, vectorised over frames."""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.chunks import frame_chunks
from refm_opt.kinematic_chain import chain_forward
from refm_opt.skeleton import Motion, Skeleton


def forward_kinematics(
    skeleton: Skeleton,
    rotations: np.ndarray,
    root_translation: np.ndarray,
    joint_translations: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every joint.

    Parameters
    ----------
    skeleton : Skeleton with J joints.
    rotations : (T, J, 4) float
        Local rotations, w, x, y, z.
    root_translation : (T, 3) float, metres
        Position of joint 0.
    joint_translations : (T, J, 3) float, optional
        Local translations (default: the skeleton's rest offsets).

    Returns
    -------
    positions : (T, J, 3) float, metres
    world_rotations : (T, J, 4) float
    """
    return chain_forward(skeleton.parents, skeleton.offsets, rotations, root_translation, joint_translations)


def motion_world(skeleton: Skeleton, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """``forward_kinematics`` of a ``Motion``: positions (T, J, 3), rotations (T, J, 4)."""
    motion.check_skeleton(skeleton)
    return forward_kinematics(skeleton, motion.rotations, motion.root_translation, motion.joint_translations)


def joint_positions(skeleton: Skeleton, motion: Motion, joints) -> np.ndarray:
    """World positions (T, len(joints), 3), metres, of the joints ``joints`` (indices) of a ``Motion``.

    Computed by frame chunks (``chunks.FRAME_CHUNK``) keeping only those joints, so a long clip of a large rig
    never holds its full (T, J) kinematics; bit-identical to ``motion_world(...)[0][:, joints]``.
    """
    motion.check_skeleton(skeleton)
    joints = np.asarray(joints, dtype=np.int64)
    out = np.empty((motion.num_frames, joints.size, 3))
    for a, b in frame_chunks(motion.num_frames):
        out[a:b] = motion_world(skeleton, motion.frames(a, b))[0][:, joints]
    return out


def local_from_world(skeleton: Skeleton, world_rotations: np.ndarray) -> np.ndarray:
    """Local rotations (T, J, 4) from world rotations (T, J, 4): ``conj(W[parent]) * W[j]``."""
    world_rotations = np.asarray(world_rotations, dtype=float)
    local = world_rotations.copy()
    par = skeleton.parents[1:]
    local[:, 1:] = quat.multiply(quat.conjugate(world_rotations[:, par]), world_rotations[:, 1:])
    return local
