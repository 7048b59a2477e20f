"""Cuts in a clip: frame steps where the root jumps faster than a body can move.

A motion-capture take often starts with a calibration pose somewhere else,
and edited clips join takes: the root then moves metres in one frame. No
contact, pin or filter should reach across such a step, and no metric
should read it as motion (a foot "sliding" 2 m in a thirtieth of a second).
A step is a cut when the root moves faster than ``CUT_SPEED`` leg lengths
per second: 25, about 22 m/s for a 0.85 m leg, twice a sprint, so a cut is
never mistaken for fast motion at any usual frame rate.
"""

from __future__ import annotations

import numpy as np


CUT_SPEED = 25.0  # leg lengths per second
def cut_steps(root: np.ndarray, fps: float, leg_length: float, max_speed: float = CUT_SPEED) -> np.ndarray:
    """(T - 1,) bool: whether the step from frame t to t + 1 of a root trajectory (T, 3), metres, is a cut."""
    if root.shape[0] < 2:
        return np.zeros(0, bool)
    speed = np.linalg.norm(np.diff(root, axis=0), axis=-1) * fps / max(leg_length, 1e-9)
    return speed > max_speed


def segments(cuts: np.ndarray) -> list[tuple[int, int]]:
    """Half-open frame ranges between the cut steps (T - 1,) of a clip of T frames."""
    T = cuts.size + 1
    bounds = [0] + [int(t) + 1 for t in np.flatnonzero(cuts)] + [T]
    return list(zip(bounds[:-1], bounds[1:]))
