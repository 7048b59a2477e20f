"""Yaw canonicaliser: turn a clip to face +Z, exactly invertibly (parameter free).

Facing (DESIGN.md): ``f = normalise(P_hor R(q_hips[0]) e_fwd)`` with
``e_fwd`` the hips' local axis that points forward in the rig's T-pose
reference (``ReferencePose.forward_local``) and ``P_hor`` the projection on
the ground plane. Where that axis is within about 78 degrees of vertical
(``|P_hor R e_fwd| < 0.2``: a lying or a rig whose hips bone points along
the body), the facing comes from the hips/shoulders plane instead:
``left = (LeftUpLeg - RightUpLeg) + (LeftArm - RightArm)``, ``f = left x up``
projected; if that is degenerate too, the clip counts as facing +Z.

``g`` is the rotation about +Y taking +Z to ``f``. Canonicalising applies
``g^-1`` to the skeleton root (rotation and translation, about the world
origin); every other joint is untouched, so pitch, roll and the rest of the
pose are unchanged. ``decanonicalise`` re-applies ``g``. Equivariance:
``canonicalise(yaw(z, a))`` equals ``canonicalise(z)`` for any yaw ``a``.
"""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.kinematics import motion_world
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Motion, Skeleton

MIN_HORIZONTAL = 0.2


def apply_yaw(motion: Motion, yaw: float) -> Motion:
    """``motion`` turned by ``yaw`` radians about +Y through the world origin (root joint only)."""
    q = quat.yaw_quaternion(np.float64(yaw))
    rot = motion.rotations.copy()
    rot[:, 0] = quat.multiply(q, rot[:, 0])
    tr = quat.rotate(q, motion.root_translation)
    jt = None
    if motion.joint_translations is not None:
        jt = motion.joint_translations.copy()
        jt[:, 0] = tr
    return Motion(rot, tr, motion.fps, jt)


def _yaw_of(direction: np.ndarray) -> float | None:
    h = np.array([direction[0], direction[2]])
    n = np.linalg.norm(h)
    if n < MIN_HORIZONTAL:
        return None
    return float(np.arctan2(h[0], h[1]))  # angle from +Z towards +X


def facing_yaw(skeleton: Skeleton, motion: Motion, mapping: RigMapping, forward_local: np.ndarray) -> float:
    """Heading ``g`` (radians about +Y, 0 = facing +Z) of frame 0 of ``motion`` (see module notes)."""
    first = motion.frames(0, 1)
    pos, rot = motion_world(skeleton, first)
    hips = mapping.rig_index("Hips")
    yaw = _yaw_of(quat.rotate(rot[0, hips], forward_local))
    if yaw is not None:
        return yaw
    g = mapping.rig_index
    p = pos[0]
    left = (p[g("LeftUpLeg")] - p[g("RightUpLeg")]) + (p[g("LeftArm")] - p[g("RightArm")])
    left = left / max(np.linalg.norm(left), 1e-12)
    yaw = _yaw_of(np.cross(left, np.array([0.0, 1.0, 0.0])))
    return 0.0 if yaw is None else yaw


def canonicalise(
    skeleton: Skeleton, motion: Motion, mapping: RigMapping, forward_local: np.ndarray
) -> tuple[Motion, float]:
    """The clip turned to face +Z and the heading ``g`` (radians) that ``decanonicalise`` restores."""
    yaw = facing_yaw(skeleton, motion, mapping, forward_local)
    return apply_yaw(motion, -yaw), yaw


def decanonicalise(motion: Motion, yaw: float) -> Motion:
    """Restore the heading removed by ``canonicalise``."""
    return apply_yaw(motion, yaw)
