"""Foot contact detection on a source motion and contact pinning of target trajectories.

Detection (per joint, e.g. an ankle or a toe): a frame is in contact when
the joint is within ``height_fraction`` x leg length above its contact
height (the 5th percentile of its height over the clip) **and** its
horizontal speed is under ``speed_fraction`` x leg length per second
(central differences). Both thresholds scale with the character: for a
0.85 m leg the defaults are 5.1 cm and 0.43 m/s. Runs shorter than
``min_run_s`` are dropped and gaps shorter than ``min_run_s`` between two
runs are filled, so one noisy frame neither starts nor breaks a contact.

Pinning: during each contact run the joint is held at one position (the
mean of its free trajectory over the run, never below its floor height);
over ``blend_s`` before and after a run the correction fades in and out
with a smoothstep, so the trajectory stays continuous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactConfig:
    """Contact thresholds (fractions of the leg length) and timing (seconds)."""

    height_fraction: float = 0.06
    speed_fraction: float = 0.5
    min_run_s: float = 0.05
    blend_s: float = 0.1


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` runs of True in a (T,) bool array."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[0::2], edges[1::2]))


def clean_runs(mask: np.ndarray, min_frames: int) -> np.ndarray:
    """(T,) bool: gaps shorter than ``min_frames`` between runs filled, then runs shorter than it dropped."""
    out = mask.copy()
    runs = _runs(out)
    for (_, stop), (start, _) in zip(runs[:-1], runs[1:]):
        if start - stop < min_frames:
            out[stop:start] = True
    for start, stop in _runs(out):
        if stop - start < min_frames:
            out[start:stop] = False
    return out


def detect_contacts(positions: np.ndarray, fps: float, leg_length: float, config: ContactConfig = ContactConfig()) -> np.ndarray:
    """Contact frames (T,) bool of one joint's world trajectory (T, 3), metres, y up."""
    T = positions.shape[0]
    if T == 0:
        return np.zeros(0, bool)
    height = positions[:, 1] - np.percentile(positions[:, 1], 5.0)
    if T > 1:
        speed = np.linalg.norm(np.gradient(positions[:, [0, 2]], axis=0), axis=-1) * fps
    else:
        speed = np.zeros(1)
    low = height <= config.height_fraction * leg_length
    slow = speed <= config.speed_fraction * leg_length
    return clean_runs(low & slow, max(1, int(round(config.min_run_s * fps))))


def pin_offsets(free: np.ndarray, contact: np.ndarray, floor_height: float, blend_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Corrections that hold a joint still during its contact runs.

    Parameters
    ----------
    free : (T, 3) float, metres, the joint's trajectory without pinning.
    contact : (T,) bool contact frames.
    floor_height : the joint's height (m) when standing on the floor; pins are never lower.
    blend_frames : ramp length on each side of a run.

    Returns
    -------
    offset : (T, 3) float, metres: ``pin - free`` of the nearest run (0 far from any run).
    weight : (T,) float in [0, 1]: how much of ``offset`` to apply (1 inside a run).
    """
    T = free.shape[0]
    runs = _runs(contact)
    if not runs:
        return np.zeros_like(free), np.zeros(T)
    pins = []
    for start, stop in runs:
        pin = free[start:stop].mean(axis=0)
        pin[1] = max(pin[1], floor_height)
        pins.append(pin)
    # Each frame takes the pin of its nearest run (inside a run: that run) ...
    starts = np.array([a for a, _ in runs])
    lasts = np.array([b - 1 for _, b in runs])
    idx = np.arange(T)
    gap = np.maximum(np.maximum(starts[None] - idx[:, None], idx[:, None] - lasts[None]), 0)  # (T, R)
    nearest = np.argmin(gap, axis=1)
    g = gap[idx, nearest]
    # ... and a smoothstep ramp that is 0 by the midpoint to the neighbouring run, so switching pins is continuous.
    before = np.where(nearest > 0, starts[nearest] - lasts[np.maximum(nearest - 1, 0)], T)
    after = np.where(nearest < len(runs) - 1, starts[np.minimum(nearest + 1, len(runs) - 1)] - lasts[nearest], T)
    side_gap = np.where(idx < starts[nearest], before, after)
    ramp = np.minimum(blend_frames + 1.0, (side_gap - 1.0) / 2.0)
    s = np.clip(1.0 - g / np.maximum(ramp, 1e-9), 0.0, 1.0)
    weight = s * s * (3.0 - 2.0 * s)
    return np.array(pins)[nearest] - free, weight
