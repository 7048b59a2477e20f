"""Length units: names, factors to metres, and a guess from a skeleton's size.

The guess: a humanoid's *span* (the longest joint-to-joint path through the
hierarchy, hand to hand or head to foot, which does not depend on the pose)
is close to its standing height. Of the units below, the one that makes the
span closest to 1.7 m (on a log scale) is taken. Inches and centimetres are
told apart by that rule too (a 1.7 m human is 67 in, 170 cm); pass the unit
explicitly where the guess cannot know (dolls, giants, robots).
"""

from __future__ import annotations

import math

import numpy as np

UNIT_TO_METRES = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254}
TYPICAL_HEIGHT_M = 1.7


def skeleton_span(parents: np.ndarray, offsets: np.ndarray) -> float:
    """Longest path between two joints along the bones (tree diameter), in the offsets' unit.

    Parameters
    ----------
    parents : (J,) int, parents before children.
    offsets : (J, 3) float.
    """
    J = len(parents)
    length = np.linalg.norm(np.asarray(offsets, float), axis=1)
    down = np.zeros(J)  # longest path from joint j down into its subtree
    best = 0.0
    for j in range(J - 1, 0, -1):
        p = parents[j]
        cand = down[j] + length[j]
        best = max(best, down[p] + cand)
        down[p] = max(down[p], cand)
    return float(max(best, down[0]))


def unit_factor(units: str | float) -> float:
    """Metres per file unit for a unit name (``m, dm, cm, mm, in``) or a positive number."""
    if isinstance(units, (int, float)) and not isinstance(units, bool):
        if not (math.isfinite(units) and units > 0):
            raise ValueError(f"unit factor must be a positive number, got {units!r}")
        return float(units)
    key = str(units).strip().lower()
    aliases = {"metres": "m", "meters": "m", "centimetres": "cm", "centimeters": "cm", "millimetres": "mm",
               "millimeters": "mm", "inches": "in", "inch": "in", "decimetres": "dm", "decimeters": "dm"}
    key = aliases.get(key, key)
    if key not in UNIT_TO_METRES:
        try:
            return unit_factor(float(key))
        except ValueError:
            raise ValueError(f"unknown unit {units!r}; use one of {sorted(UNIT_TO_METRES)} or a factor to metres") from None
    return UNIT_TO_METRES[key]


def unit_name(metres_per_unit: float) -> str:
    """The name of a unit of ``metres_per_unit`` (within 1e-9 relative), else the factor as text."""
    for name, factor in UNIT_TO_METRES.items():
        if abs(metres_per_unit - factor) <= 1e-9 * factor:
            return name
    return f"{metres_per_unit:g}"


def guess_unit(span: float) -> str:
    """The unit name that makes a skeleton of this ``span`` (file units) closest to 1.7 m tall."""
    if not span > 0:
        return "m"
    return min(UNIT_TO_METRES, key=lambda u: abs(math.log(span * UNIT_TO_METRES[u] / TYPICAL_HEIGHT_M)))
