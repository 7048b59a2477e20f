"""Root placement shared by the initialisers: foot clearance, the target's floor, the root from the hips.

The source's foot clearance ``c_s`` is its contact height: ``CONTACT_PERCENTILE`` over frames of its lowest
foot joint's height; the target's ``c_t`` is its lowest foot joint above its lowest rest vertex.
"""

from __future__ import annotations

import numpy as np

from refm_opt.canonical import FOOT_JOINTS
from refm_opt.chunks import frame_chunks
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.rig import RigPair
from refm_opt.skeleton import Skeleton

CONTACT_PERCENTILE = 5.0  # the foot clearance: this percentile over frames of the lowest foot joint's height


def foot_indices(mapping: RigMapping) -> list[int]:
    """Rig indices of the mapped ``canonical.FOOT_JOINTS``."""
    return mapping.rig_indices(FOOT_JOINTS)


def foot_clearance(lowest_foot: np.ndarray) -> float:
    """Height (m) of the lowest foot joint when in contact: ``CONTACT_PERCENTILE`` over frames of the lowest
    foot joint's height per frame (T,)."""
    return float(np.percentile(lowest_foot, CONTACT_PERCENTILE))


def contact_clearance(positions: np.ndarray, mapping: RigMapping) -> float:
    """``foot_clearance`` of world joint positions (T, J, 3)."""
    return foot_clearance(positions[:, foot_indices(mapping), 1].min(axis=1))


def target_clearance(pair: RigPair, joints: list[int], source_clearance: float, ratio: float) -> float:
    """Height (m) above the floor of the lowest of the target's ``joints`` in its rest pose.

    The floor is the lowest rest vertex; without a mesh, ``ratio`` x the source's clearance.
    """
    tgt = pair.target
    if tgt.character is None:
        return ratio * source_clearance
    rest_pos = tgt.skeleton.rest_world[0]
    return float(rest_pos[joints, 1].min() - tgt.character.vertices[:, 1].min())


def root_from_hips(skeleton: Skeleton, mapping: RigMapping, rotations: np.ndarray, hips: np.ndarray) -> np.ndarray:
    """Root translation (T, 3) that puts the mapped hips at ``hips`` (T, 3) given local ``rotations`` (T, J, 4)."""
    h = mapping.rig_index("Hips")
    if h == 0:
        return hips.copy()
    root = np.empty_like(hips)
    for a, b in frame_chunks(rotations.shape[0]):  # bounded memory on long clips
        pos, _ = forward_kinematics(skeleton, rotations[a:b], np.zeros((b - a, 3)), None)
        root[a:b] = hips[a:b] - pos[:, h]
    return root
