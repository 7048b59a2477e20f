"""Copy initialisation: world-space rotation deltas relative to each rig's T-pose reference.

For every canonical joint mapped on both rigs::

    W_target[t] = W_source[t] * C,   C = conj(W_source_ref) * W_target_ref

so each target bone points where the source bone points, whatever the two
rigs' rest poses (T or A) and bone-local axes (with ``align="rest"``
references: turns as the source bone turns from its rest; see
``refm_opt.reference_pose``). A ``C`` within ``IDENTITY_TOL`` of the
identity is the identity: where the two references agree, the target
takes the source's world rotation bit for bit, whichever alignment made
them. Target joints that are only
on the target keep their reference local rotation; extra joints with the
same name on both rigs copy their local rotation change.

Root: the canonical hips follow the source hips scaled by the hip-height
ratio ``k = h_target / h_source`` (hips above the lowest foot joint in the
reference poses). Horizontally ``x_t = k x_s``; vertically the source's
foot clearance ``c_s`` (5th percentile over frames of its lowest foot joint
height, i.e. its contact height) maps to the target's ``c_t`` (lowest foot
joint above the lowest rest vertex, or ``k c_s`` without a mesh):
``y_t = c_t + k (y_s - c_s)``. Onto the source's own skeleton this is the
identity.
"""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.canonical import topology
from refm_opt.chunks import frame_chunks
from refm_opt.kinematics import local_from_world, motion_world
from refm_opt.retarget.root_placement import foot_clearance, foot_indices, root_from_hips, target_clearance
from refm_opt.rig import RigPair
from refm_opt.skeleton import Motion


def _drivers(pair: RigPair) -> tuple[np.ndarray, dict[int, int]]:
    """Per target joint, the source joint whose world delta drives it (-1: none), and the extra joints copied by name."""
    src, tgt = pair.source, pair.target
    tskel = tgt.skeleton
    driven = -np.ones(tskel.num_joints, dtype=np.int64)
    for c in range(len(topology())):
        js, jt = src.mapping.to_rig[c], tgt.mapping.to_rig[c]
        if js >= 0 and jt >= 0:
            driven[jt] = js
    by_name = {}
    src_extra = set(src.mapping.extra)
    for name in tgt.mapping.extra:
        if name in src_extra and not tskel.is_end[tskel.index[name]]:
            by_name[tskel.index[name]] = src.skeleton.index[name]
    return driven, by_name


IDENTITY_TOL = 1e-12  # a reference offset C this close to the identity (max abs difference) is the identity


def reference_offsets(pair: RigPair, driven: np.ndarray) -> np.ndarray:
    """(J, 4) per target joint ``C = conj(W_source_ref) W_target_ref`` of its driving source joint (module
    notes), the identity where within ``IDENTITY_TOL`` of it (or the joint is not driven)."""
    offsets = np.tile(quat.identity(), (driven.size, 1))
    for j in np.flatnonzero(driven >= 0):
        c = quat.multiply(quat.conjugate(pair.source_ref.world_rotations[driven[j]]), pair.target_ref.world_rotations[j])
        c = c if c[0] >= 0 else -c
        if np.abs(c - quat.identity()).max() > IDENTITY_TOL:
            offsets[j] = c
    return offsets


def _copy_world(pair: RigPair, local_source: np.ndarray, world_source: np.ndarray,
                driven: np.ndarray, by_name: dict[int, int], offsets: np.ndarray) -> np.ndarray:
    """Target world rotations (T, J, 4) from the source's local and world rotations (T, Js, 4) (module notes)."""
    tskel = pair.target.skeleton
    s_ref_l, t_ref_l = pair.source_ref.local_rotations, pair.target_ref.local_rotations
    identity = quat.identity()
    T = local_source.shape[0]
    world = np.empty((T, tskel.num_joints, 4))
    for j in range(tskel.num_joints):
        js = driven[j]
        if js >= 0:
            same = np.array_equal(offsets[j], identity)
            world[:, j] = world_source[:, js] if same else quat.multiply(world_source[:, js], offsets[j])
            continue
        if j in by_name:
            k = by_name[j]
            local = quat.multiply(quat.multiply(local_source[:, k], quat.conjugate(s_ref_l[k])), t_ref_l[j])
        else:
            local = np.broadcast_to(t_ref_l[j], (T, 4))
        world[:, j] = local if j == 0 else quat.multiply(world[:, tskel.parents[j]], local)
    return world


def _copy_frames(pair: RigPair, motion: Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Target local rotations (T, J, 4) before sign continuity, source hips positions (T, 3) and lowest foot
    joint heights (T,) in metres, computed by chunks of frames (``refm_opt.chunks``: bounded memory)."""
    src, tgt = pair.source, pair.target
    driven, by_name = _drivers(pair)
    offsets = reference_offsets(pair, driven)
    T = motion.num_frames
    rotations = np.empty((T, tgt.skeleton.num_joints, 4))
    hips = np.empty((T, 3))
    lowest_foot = np.empty(T)
    h, feet = src.mapping.rig_index("Hips"), foot_indices(src.mapping)
    for a, b in frame_chunks(T):
        part = motion.frames(a, b)
        s_pos, s_rot = motion_world(src.skeleton, part)
        rotations[a:b] = local_from_world(tgt.skeleton, _copy_world(pair, part.rotations, s_rot, driven, by_name, offsets))
        hips[a:b] = s_pos[:, h]
        lowest_foot[a:b] = s_pos[:, feet, 1].min(axis=1)
    return rotations, hips, lowest_foot


def copy_rotations(pair: RigPair, motion: Motion) -> np.ndarray:
    """Local rotations (T, J, 4) of the target skeleton that copy ``motion``'s world deltas (module notes)."""
    return quat.sign_continuity(_copy_frames(pair, motion)[0], axis=0)


def copy_retarget(pair: RigPair, motion: Motion | None = None) -> Motion:
    """Retarget ``motion`` (default: the source rig's motion) onto the target skeleton by copying.

    Returns
    -------
    Motion on ``pair.target.skeleton`` with the source's frames and fps.
    """
    src, tgt = pair.source, pair.target
    motion = src.motion if motion is None else motion
    if motion is None:
        raise ValueError("copy_retarget needs a source motion")
    rotations, hips_s, lowest_foot = _copy_frames(pair, motion)
    rotations = quat.sign_continuity(rotations, axis=0)
    ratio = pair.hips_ratio
    c_s = foot_clearance(lowest_foot)
    c_t = target_clearance(pair, foot_indices(tgt.mapping), c_s, ratio)
    hips_t = np.empty_like(hips_s)
    hips_t[:, [0, 2]] = ratio * hips_s[:, [0, 2]]
    hips_t[:, 1] = c_t + ratio * (hips_s[:, 1] - c_s)
    root_translation = root_from_hips(tgt.skeleton, tgt.mapping, rotations, hips_t)
    return Motion(rotations, root_translation, motion.fps)
