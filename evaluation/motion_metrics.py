"""Joint-space metrics: Curv, MSE, foot skating, and the Sem_sim slot.

- **Curv**: mean joint acceleration norm over the canonical joints the rig
  maps, by second differences at the clip's fps, in m/s^2.
- **MSE** (as the report implements it): the mean *Euclidean* (not squared)
  joint position error against a ground-truth motion, divided by the
  character's height, over the canonical joints both rigs map. Height from
  rest-pose chains: the bone lengths from the head (top) down the spine to
  the hips plus hips to left toe.
- **Foot skating** (``foot_skate``, m/s): the mean horizontal speed of the
  target's foot and toe joints over the frame steps where the *source's*
  same joint is in contact at both ends, by the product's own detector
  (``refm_opt.retarget.contacts.detect_contacts`` on the source, as the IK
  initialisation uses it): the slide of a foot that should be planted.
  The frames where the IK's pin fades in and out are source contacts too,
  so they count. ``None`` without a source.
- **Height-weighted foot skating** (``foot_skate_weighted``, m/s), free of
  any contact detector: per foot joint and frame step, the horizontal speed
  times ``2 - 2^(h / H)`` for ``h < H`` (0 above), ``h`` the joint's height
  above its own standing height (rest height over the floor), ``H =
  SKATE_HEIGHT`` x height / 1.7, averaged over all steps and foot joints (as
  in the motion-generation literature, with the standing height as zero so
  that an ankle joint, 8 cm up when standing, can count).
- Both leave out steps across a cut (the root jumping, e.g. from a
  calibration pose to the take; ``refm_opt.cuts``): they are not motion.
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
from refm_opt.kinematics import joint_positions
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.plugins import SemanticModel
from refm_opt.rig_measures import rest_leg_length, rig_height
from refm_opt.cuts import cut_steps
from refm_opt.retarget.contacts import detect_contacts
from refm_opt.skeleton import Motion, Skeleton

SKATE_HEIGHT = 0.05  # H of the height-weighted foot skating, metres for a 1.7 m character

def canonical_positions(skeleton: Skeleton, mapping: RigMapping, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World positions (T, M, 3) of the M mapped canonical joints and their canonical indices (M,)."""
    canon = np.flatnonzero(mapping.to_rig >= 0)
    return joint_positions(skeleton, motion, mapping.to_rig[canon]), canon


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
    pos = joint_positions(skeleton, motion, mapping.to_rig[shared])
    gt = joint_positions(gt_skeleton, gt_motion, gt_mapping.to_rig[shared])
    err = np.linalg.norm(pos - gt, axis=-1)
    return float(err.mean() / rig_height(gt_skeleton, gt_mapping))


def _foot_steps(skeleton: Skeleton, mapping: RigMapping, motion: Motion, names: tuple[str, ...]):
    """Foot positions (T, F, 3) of the joints ``names`` (all mapped), horizontal speeds (T-1, F) in m/s, and
    the (T-1,) bool frame steps that are motion (not across a cut)."""
    p = joint_positions(skeleton, motion, mapping.rig_indices(names))
    speed = np.linalg.norm(p[1:, :, [0, 2]] - p[:-1, :, [0, 2]], axis=-1) * motion.fps
    cut = cut_steps(motion.root_translation, motion.fps, rest_leg_length(skeleton, mapping))
    return p, speed, ~cut


def foot_skating(skeleton: Skeleton, mapping: RigMapping, motion: Motion,
                 source: tuple[Skeleton, RigMapping, Motion] | None) -> float | None:
    """Mean horizontal speed (m/s) of the foot joints during the source's contacts (module notes).

    ``source``: (skeleton, mapping, motion) with the motion's frames; None gives None. 0 when the source has
    no contact step (or the clip fewer than 2 frames).
    """
    if source is None:
        return None
    src_sk, src_map, src_motion = source
    if src_motion.num_frames != motion.num_frames:
        raise ValueError(f"foot skating needs the source's frames: {src_motion.num_frames} vs {motion.num_frames}")
    names = tuple(n for n in FOOT_JOINTS if mapping.rig_index(n) >= 0 and src_map.rig_index(n) >= 0)
    if motion.num_frames < 2 or not names:
        return 0.0
    src_feet = joint_positions(src_sk, src_motion, [src_map.rig_index(n) for n in names])
    leg = rest_leg_length(src_sk, src_map)
    contact = np.stack([detect_contacts(src_feet[:, k], src_motion.fps, leg) for k in range(len(names))], axis=1)
    _, speed, moving = _foot_steps(skeleton, mapping, motion, names)
    both = contact[1:] & contact[:-1] & moving[:, None]
    return float(speed[both].mean()) if both.any() else 0.0


def foot_skating_weighted(skeleton: Skeleton, mapping: RigMapping, motion: Motion, floor: float = 0.0) -> float:
    """Height-weighted horizontal foot speed (m/s), no contact detector (module notes); 0 under 2 frames."""
    names = tuple(n for n in FOOT_JOINTS if mapping.rig_index(n) >= 0)
    if motion.num_frames < 2 or not names:
        return 0.0
    p, speed, moving = _foot_steps(skeleton, mapping, motion, names)
    standing = skeleton.rest_world[0][mapping.rig_indices(names), 1] - floor
    h = np.maximum(0.5 * (p[1:, :, 1] + p[:-1, :, 1]) - floor - standing[None], 0.0)  # (T-1, F) at mid-step
    H = SKATE_HEIGHT * rig_height(skeleton, mapping) / 1.7
    weight = np.clip(2.0 - np.exp2(h / H), 0.0, 1.0)
    return float((speed * weight)[moving].mean()) if moving.any() else 0.0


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
