"""The canonical 65-joint Mixamo topology (22 body, 40 finger, 3 end joints).

Loaded once from the packaged fact list ``data/mixamo65.tsv``.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

SIDES = ("Left", "Right")
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")
# Joints that must be present on every rig (arm and leg chains, hips, head).
REQUIRED = ("Hips", "Head") + tuple(
    f"{s}{j}" for s in SIDES for j in ("UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand")
)
FOOT_JOINTS = ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")  # the joints that touch the floor
# The editable joints of ``core22_limbs``: arm and leg chains.
LIMB_JOINTS = tuple(f"{s}{j}" for s in SIDES for j in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase"))


class CanonicalTopology:
    """Names (65,), parents (65,) and groups (65,) of the canonical skeleton."""

    def __init__(self, names: tuple[str, ...], parents: np.ndarray, groups: tuple[str, ...]):
        self.names = names
        self.parents = parents
        self.groups = groups
        self.index = {n: i for i, n in enumerate(names)}
        kids: list[list[int]] = [[] for _ in names]
        for j in range(1, len(names)):
            kids[parents[j]].append(j)
        self.children = tuple(tuple(k) for k in kids)

    def __len__(self) -> int:
        return len(self.names)

    def indices(self, names) -> np.ndarray:
        """Indices (N,) of canonical joint ``names``."""
        return np.array([self.index[n] for n in names], dtype=np.int64)


@lru_cache(maxsize=1)
def topology() -> CanonicalTopology:
    """The canonical topology (cached)."""
    text = resources.files("refm_opt").joinpath("data/mixamo65.tsv").read_text(encoding="utf-8")
    names, parents, groups = [], [], []
    for line in text.splitlines():
        if not line.strip() or line.startswith("#") or line.startswith("name\t"):
            continue
        name, parent, group = line.split("\t")[:3]
        names.append(name)
        parents.append(-1 if parent == "-" else names.index(parent))
        groups.append(group)
    return CanonicalTopology(tuple(names), np.array(parents, dtype=np.int64), tuple(groups))
