"""Sizes of a rig in its rest pose: leg length, height along the joint chains (metres).

The mesh's own height is ``Character.height``. ``learned.features.leg_length`` is the torch twin of
``rest_leg_length`` over batches of body positions (tested equal).
"""

from __future__ import annotations

import numpy as np

from refm_opt.canonical import SIDES
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Skeleton

LEG_JOINTS = ("UpLeg", "Leg", "Foot")
_HEIGHT_CHAINS = (("HeadTop_End", "Head", "Neck", "Spine2", "Spine1", "Spine", "Hips"),
                  ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToe_End"))


def rest_leg_length(skeleton: Skeleton, mapping: RigMapping) -> float:
    """Mean thigh + shin length (m) over the mapped legs; without legs, half the rest height of the joints."""
    pos = skeleton.rest_world[0]
    lengths = []
    for side in SIDES:
        hip, knee, ankle = (mapping.rig_index(side + n) for n in LEG_JOINTS)
        if min(hip, knee, ankle) >= 0:
            lengths.append(np.linalg.norm(pos[knee] - pos[hip]) + np.linalg.norm(pos[ankle] - pos[knee]))
    return float(np.mean(lengths)) if lengths else 0.5 * float(np.ptp(pos[:, 1]))


def rig_height(skeleton: Skeleton, mapping: RigMapping) -> float:
    """Height (m) from rest-pose chains: head (top) down the spine to the hips, hips to the left toe."""
    rest = skeleton.rest_world[0]
    total = 0.0
    for chain in _HEIGHT_CHAINS:
        joints = [mapping.rig_index(n) for n in chain if mapping.rig_index(n) >= 0]
        total += float(np.linalg.norm(np.diff(rest[joints], axis=0), axis=1).sum())
    return total
