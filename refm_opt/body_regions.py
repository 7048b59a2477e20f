"""Body regions of a skinned character, shared by the penetration metric and the E_pen energy term.

Every vertex takes the region of its dominant skin joint (largest weight),
read on the canonical topology: ``left_arm``/``right_arm`` (upper arm,
forearm, hand and fingers; the clavicle counts as torso), ``left_leg``/
``right_leg`` (thigh to toes), ``head`` (head and its end joint; the neck
counts as torso) and ``torso`` (hips, spine, neck, clavicles). A joint the
mapping does not know takes the region of its nearest mapped ancestor (twist
bones, extra roots above the hips count as torso).

The query groups are the four limbs and the head; each is tested against
every other vertex of the body. For the strict metric the torso is split
further into *parts* by dominant joint: the clavicles (``left_shoulder``,
``right_shoulder``: armpits), ``hips`` (groin) and ``neck`` are each group's
junction part (``GROUP_JUNCTION``), the spine joints the ``torso`` part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refm_opt.canonical import topology
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character

REGIONS = ("torso", "head", "left_arm", "right_arm", "left_leg", "right_leg")
PARTS = REGIONS + ("left_shoulder", "right_shoulder", "hips", "neck")
GROUP_JUNCTION = {"left_arm": "left_shoulder", "right_arm": "right_shoulder", "left_leg": "hips",
                  "right_leg": "hips", "head": "neck"}
QUERY_GROUPS = ("left_arm", "right_arm", "left_leg", "right_leg", "head")
# Query vertices nearer a group's root joint than this fraction of its root bone's length are left out
# (the strict Pen metric and E_pen): next to a joint, skin folds into the neighbour by construction.
ROOT_RADIUS = 0.35
# The canonical joint where each query group meets the rest of the body, and
# the bone whose length scales the strict metric's exclusion radii.
GROUP_ROOT = {
    "left_arm": ("LeftArm", "LeftForeArm"),
    "right_arm": ("RightArm", "RightForeArm"),
    "left_leg": ("LeftUpLeg", "LeftLeg"),
    "right_leg": ("RightUpLeg", "RightLeg"),
    "head": ("Head", "Neck"),
}


def canonical_part(name: str) -> str:
    """Part (``PARTS``) of a canonical joint name: its region, with the torso's junction joints apart."""
    junction = {"LeftShoulder": "left_shoulder", "RightShoulder": "right_shoulder", "Hips": "hips", "Neck": "neck"}
    return junction.get(name, canonical_region(name))


def canonical_region(name: str) -> str:
    """Region of a canonical joint name."""
    for side, prefix in (("left", "Left"), ("right", "Right")):
        if name.startswith(prefix):
            rest = name[len(prefix):]
            if rest == "Shoulder":
                return "torso"
            if rest.startswith(("Arm", "ForeArm", "Hand")):
                return f"{side}_arm"
            return f"{side}_leg"
    return "head" if name.startswith("Head") else "torso"


@dataclass(frozen=True)
class BodyRegions:
    """Region index (into ``REGIONS``) per vertex and the rest position of each group's root.

    Attributes
    ----------
    labels : (V,) int, region index into ``REGIONS``
    parts : (V,) int, part index into ``PARTS``
    root_positions : dict group -> (3,) float, metres (rest pose)
    root_bone_lengths : dict group -> float, metres
    """

    labels: np.ndarray
    parts: np.ndarray
    root_positions: dict[str, np.ndarray]
    root_bone_lengths: dict[str, float]

    def mask(self, region: str) -> np.ndarray:
        """(V,) bool of the vertices in ``region``."""
        return self.labels == REGIONS.index(region)


def body_regions(character: Character, mapping: RigMapping) -> BodyRegions:
    """Label the vertices of ``character`` by region (see module notes)."""
    topo = topology()
    sk = character.skeleton
    joint_part = np.full(sk.num_joints, -1, dtype=np.int64)
    for c, j in enumerate(mapping.to_rig):
        if j >= 0:
            joint_part[j] = PARTS.index(canonical_part(topo.names[c]))
    for j in range(sk.num_joints):  # parents come first, so ancestors are already labelled
        if joint_part[j] < 0:
            p = sk.parents[j]
            joint_part[j] = joint_part[p] if p >= 0 else PARTS.index("torso")
    part_region = np.array([REGIONS.index(p) if p in REGIONS else REGIONS.index("torso") for p in PARTS])
    dominant = character.skin_joints[np.arange(character.num_vertices), np.argmax(character.skin_weights, axis=1)]
    rest_pos = sk.rest_world[0]
    roots, lengths = {}, {}
    for group, (root, child) in GROUP_ROOT.items():
        r, k = mapping.rig_index(root), mapping.rig_index(child)
        roots[group] = rest_pos[r]
        lengths[group] = float(np.linalg.norm(rest_pos[k] - rest_pos[r]))
    parts = joint_part[dominant]
    return BodyRegions(part_region[parts], parts, roots, lengths)
