"""Analytic two-bone IK (thigh-shin-foot, upper arm-forearm-hand), vectorised over frames.

A chain ``A -> B -> C`` (root, middle, end joint) with bone lengths ``a``
and ``b`` is solved so that ``C`` reaches the target ``P``:

- the distance ``d = |P - A|`` is clamped to ``[|a - b|, a + b]``: an
  unreachable target gives a straight limb pointing at it (never NaN);
- the swivel (the plane of the bend) is kept from the current pose: the
  middle joint moves in the plane spanned by ``P - A`` and the current
  ``B - A``; a straight current limb takes the plane from ``pole_hint``
  (for a knee, the knee's forward direction);
- ``A`` turns by the shortest arc from its current bone to the new one
  (keeping its twist), then ``B`` by the shortest arc onto ``P``.

Everything is in world space; ``apply_chain_deltas`` writes the two world
rotation changes into a pose and keeps the end joint's world orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.skeleton import Skeleton


@dataclass(frozen=True)
class Chain:
    """Three rig joint indices ``root -> middle -> end`` (e.g. LeftUpLeg, LeftLeg, LeftFoot)."""

    root: int
    middle: int
    end: int


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 1e-12)


def solve_two_bone(
    a_pos: np.ndarray, b_pos: np.ndarray, c_pos: np.ndarray, target: np.ndarray, pole_hint: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotation changes of the root and middle joints that bring the end joint to ``target``.

    Parameters
    ----------
    a_pos, b_pos, c_pos : (T, 3) float, metres
        Current positions of the chain's root, middle and end joints.
    target : (T, 3) float, metres
        Wanted end joint positions.
    pole_hint : (T, 3) float
        Bend direction used where the current limb is straight.

    Returns
    -------
    delta_root : (T, 4) world rotation change of the root joint (applied on the left).
    delta_middle : (T, 4) world rotation change of the middle joint, after ``delta_root``.
    reached : (T, 3) float, metres, where the end joint ends up (``target`` when reachable).
    """
    la = np.linalg.norm(b_pos - a_pos, axis=-1)
    lb = np.linalg.norm(c_pos - b_pos, axis=-1)
    to_target = target - a_pos
    dist = np.linalg.norm(to_target, axis=-1)
    u = _unit(to_target)
    # A target on the root joint has no direction: keep the current one.
    u = np.where((dist > 1e-9)[:, None], u, _unit(c_pos - a_pos))
    d = np.clip(dist, np.abs(la - lb), la + lb)
    pole = (b_pos - a_pos) - np.sum((b_pos - a_pos) * u, axis=-1, keepdims=True) * u
    straight = np.linalg.norm(pole, axis=-1) < 1e-6 * np.maximum(la, 1e-9)
    if np.any(straight):
        hint = pole_hint - np.sum(pole_hint * u, axis=-1, keepdims=True) * u
        pole = np.where(straight[:, None], hint, pole)
    pole = _unit(pole)
    cos_a = np.clip((la**2 + d**2 - lb**2) / np.maximum(2.0 * la * d, 1e-12), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a**2)
    b_new = a_pos + la[:, None] * (cos_a[:, None] * u + sin_a[:, None] * pole)
    delta_root = quat.between_vectors(b_pos - a_pos, b_new - a_pos, fallback_axis=pole)
    reached = a_pos + d[:, None] * u
    shin = quat.rotate(delta_root, c_pos - b_pos)
    delta_middle = quat.between_vectors(shin, reached - b_new, fallback_axis=pole)
    return delta_root, delta_middle, reached


def subtree(skeleton: Skeleton, joint: int) -> np.ndarray:
    """(N,) bool mask over the skeleton's joints: ``joint`` and all its descendants."""
    mask = np.zeros(skeleton.num_joints, bool)
    mask[joint] = True
    for j in range(joint + 1, skeleton.num_joints):  # parents precede children
        mask[j] = mask[skeleton.parents[j]]
    return mask


def apply_chain_deltas(
    skeleton: Skeleton, world_rotations: np.ndarray, chain: Chain, delta_root: np.ndarray, delta_middle: np.ndarray
) -> np.ndarray:
    """World rotations (T, J, 4) with the chain turned by the deltas and the end joint's subtree unchanged.

    ``delta_root`` turns the root joint and everything below it, ``delta_middle`` the middle joint
    and below; the end joint and its descendants keep their world orientation (a hand or foot
    stays oriented as it was).
    """
    out = world_rotations.copy()
    below_root = subtree(skeleton, chain.root)
    below_middle = subtree(skeleton, chain.middle)
    below_end = subtree(skeleton, chain.end)
    rest_of_root = below_root & ~below_end
    out[:, rest_of_root] = quat.multiply(delta_root[:, None], out[:, rest_of_root])
    rest_of_middle = below_middle & ~below_end
    out[:, rest_of_middle] = quat.multiply(delta_middle[:, None], out[:, rest_of_middle])
    return out
