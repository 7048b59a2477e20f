"""Joint-space metrics: Curv, MSE, foot skating, and the Sem_sim slot.

- **Curv**: mean joint acceleration norm over the canonical joints the rig
  maps, by second differences at the clip's fps, in m/s^2.
- **MSE** (as the report implements it): the mean *Euclidean* (not squared)
  joint position error against a ground-truth motion, divided by the
  character's height, over the canonical joints both rigs map. Height from
  rest-pose chains: the bone lengths from the head (top) down the spine to
  the hips plus hips to left toe.
- **Foot skating**: mean horizontal speed (m/s) of foot and toe joints while
  in contact; a joint is in contact when its height above the rest floor is
  within ``CONTACT_MARGIN`` x height / 1.7 of its rest height above the floor
  at both ends of a frame step. Steps across a cut (the root jumping, e.g.
  from a calibration pose to the take; ``refm_opt.cuts``) are not
  motion and are left out.
- **Floor penetration**: mean over frames of how far (m) the lowest skinned
  vertex is below the floor (the lowest rest vertex); 0 when never below.
- **Sem_sim**: cosine similarity of semantic embeddings of the source and
  the result through a ``SemanticModel`` (the packaged one by default,
  ``learned.semantic``), averaged over the encoder's windows of the clip;
  ``None`` without an encoder or a source.
"""

from __future__ import annotations

import numpy as np

from refm_opt.canonical import FOOT_JOINTS
from refm_opt.kinematics import motion_world
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.plugins import SemanticModel
from refm_opt.rig_measures import rest_leg_length, rig_height
from refm_opt.cuts import cut_steps
from refm_opt.skeleton import Motion, Skeleton

CONTACT_MARGIN = 0.02  # metres for a 1.7 m character

def canonical_positions(skeleton: Skeleton, mapping: RigMapping, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World positions (T, M, 3) of the M mapped canonical joints and their canonical indices (M,)."""
    pos, _ = motion_world(skeleton, motion)
    canon = np.flatnonzero(mapping.to_rig >= 0)
    return pos[:, mapping.to_rig[canon]], canon


def curvature(skeleton: Skeleton, mapping: RigMapping, motion: Motion) -> float:
    """Mean joint acceleration norm (m/s^2) over the mapped canonical joints; 0 for clips under 3 frames."""
    pos, _ = canonical_positions(skeleton, mapping, motion)
    if pos.shape[0] < 3:
        return 0.0
    acc = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) * motion.fps**2
    return float(np.linalg.norm(acc, axis=-1).mean())


def position_error(
    skeleton: Skeleton, mapping: RigMapping, motion: Motion,
    gt_skeleton: Skeleton, gt_mapping: RigMapping, gt_motion: Motion,
) -> float:
    """Height-normalised mean Euclidean joint error against a ground truth over shared canonical joints."""
    if gt_motion.num_frames != motion.num_frames:
        raise ValueError(f"ground truth has {gt_motion.num_frames} frames, the motion {motion.num_frames}")
    shared = np.flatnonzero((mapping.to_rig >= 0) & (gt_mapping.to_rig >= 0))
    pos, _ = motion_world(skeleton, motion)
    gt, _ = motion_world(gt_skeleton, gt_motion)
    err = np.linalg.norm(pos[:, mapping.to_rig[shared]] - gt[:, gt_mapping.to_rig[shared]], axis=-1)
    return float(err.mean() / rig_height(gt_skeleton, gt_mapping))


def foot_skating(skeleton: Skeleton, mapping: RigMapping, motion: Motion, floor: float = 0.0) -> float:
    """Mean horizontal speed (m/s) of foot joints while in contact (see module notes); 0 without contact."""
    feet = mapping.rig_indices(FOOT_JOINTS)
    pos, _ = motion_world(skeleton, motion)
    if pos.shape[0] < 2:
        return 0.0
    rest = skeleton.rest_world[0][feet, 1] - floor
    margin = CONTACT_MARGIN * rig_height(skeleton, mapping) / 1.7
    p = pos[:, feet]
    contact = (p[:, :, 1] - floor) <= rest[None] + margin
    cut = cut_steps(motion.root_translation, motion.fps, rest_leg_length(skeleton, mapping))
    both = contact[1:] & contact[:-1] & ~cut[:, None]
    speed = np.linalg.norm(p[1:, :, [0, 2]] - p[:-1, :, [0, 2]], axis=-1) * motion.fps
    return float(speed[both].mean()) if both.any() else 0.0


def floor_penetration(lowest: np.ndarray, floor: float) -> float:
    """Mean depth (m) below ``floor`` of the per-frame lowest vertex heights (T,)."""
    return float(np.maximum(floor - lowest, 0.0).mean()) if lowest.size else 0.0


def semantic_similarity(
    encoder: SemanticModel | None,
    source: tuple[Skeleton, RigMapping, Motion] | None,
    result: tuple[Skeleton, RigMapping, Motion],
) -> float | None:
    """Mean over windows of the cosine similarity of the two clips' embeddings (``None`` without encoder or source).

    Both clips must have the same frames (the source as retargeted: same count and rate).
    """
    if encoder is None or source is None:
        return None
    if source[2].num_frames != result[2].num_frames:
        raise ValueError(f"Sem_sim needs the source's frames: {source[2].num_frames} vs {result[2].num_frames}")
    a, b = np.atleast_2d(encoder.embed(*source)), np.atleast_2d(encoder.embed(*result))
    if a.shape != b.shape:
        raise ValueError(f"Sem_sim: the source gives {a.shape[0]} windows, the result {b.shape[0]} (frame rates differ?)")
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return float(cos.mean())
