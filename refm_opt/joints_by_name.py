"""Put a motion read from one file onto the same rig read from another (joints matched by name).

A BVH written from a glTF character lists its joints in another order and
turns end joints into End Sites; this maps such a motion back onto the
character's skeleton. Anything else is a mismatched skeleton.
"""

from __future__ import annotations

import numpy as np

from refm_opt.errors import InputError
from refm_opt.skeleton import Motion, Skeleton


def motion_for_skeleton(motion: Motion, motion_skeleton: Skeleton, skeleton: Skeleton, source: str | None = None) -> Motion:
    """``motion`` (on ``motion_skeleton``) with its tracks reordered onto ``skeleton`` by joint name.

    Joints of ``skeleton`` that the motion lacks are allowed only when they carry no animation
    (end joints and leaves with a rest rotation); they keep their rest local rotation.

    Raises
    ------
    InputError naming the joints that do not match.
    """
    if motion_skeleton.names == skeleton.names:
        return motion
    index = motion_skeleton.index
    missing = [n for j, n in enumerate(skeleton.names) if n not in index and skeleton.children[j]]
    extra = [n for j, n in enumerate(motion_skeleton.names)
             if n not in skeleton.index and not motion_skeleton.is_end[j]]
    if missing or extra:
        raise InputError(
            f"mismatched skeleton: joints missing from the motion {missing[:8]}, joints the target lacks {extra[:8]}",
            source,
        )
    T = motion.num_frames
    rot = np.broadcast_to(skeleton.rest_rotations, (T, skeleton.num_joints, 4)).copy()
    tr = None if motion.joint_translations is None else np.broadcast_to(skeleton.offsets, (T, skeleton.num_joints, 3)).copy()
    for j, n in enumerate(skeleton.names):
        k = index.get(n)
        if k is None:
            continue
        rot[:, j] = motion.rotations[:, k]
        if tr is not None:
            tr[:, j] = motion.joint_translations[:, k]
    if skeleton.index.get(motion_skeleton.names[0]) != 0:
        raise InputError(f"mismatched skeleton: the motion's root {motion_skeleton.names[0]!r} is not the target's root "
                         f"{skeleton.names[0]!r}", source)
    return Motion(rot, motion.root_translation, motion.fps, tr)
