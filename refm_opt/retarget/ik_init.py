"""IK initialisation (``--init ik``): copy, then root, foot and hand targets reached by two-bone IK.

Starting from the copied rotations (``copy_init``):

1. **Root**: with ``k`` = target / source leg length (thigh + shin, both
   sides averaged, reference poses), the hips follow ``x_t = k x_s``,
   ``z_t = k z_s`` (stride follows leg length) and ``y_t = c_t + H_t + k
   (y_s - c_s - H_s)``: the vertical motion about standing is kept in shape
   and scaled by ``k``, and standing maps to standing (``H`` the rest hips
   height above the feet, ``c`` the foot contact clearances, as in copy).
   Scaling the whole height by ``k`` would bend the knees of a target whose
   hips sit higher above its legs than the source's, even when it stands.
2. **Feet**: each ankle's free target is the copied ankle horizontally (the
   source's leg directions on the target's own bones, about the mapped
   hips) and the source ankle's height mapped like the hips' (about its own
   clearance). Contacts are detected on the source's ankle (heel)
   and toe joints (``contacts``); during a heel contact the ankle is
   pinned, during a toe-only contact the toe is (the ankle then follows
   the copied foot orientation around it), fading in and out over
   ``blend_s``. While heel and toe are both in contact (a flat foot) the
   foot also turns about the pinned ankle to hold the toe at its pin
   (``_aim_feet``): the copied foot orientation alone slid the toes at
   about 0.05 m/s over the shared clips. Ankle and toe are kept above their floor heights (their
   rest heights above the lowest rest vertex; without a target mesh, the
   lowest the source's go, mapped). Where a foot target is out
   of reach, the hips are lowered just enough (a temporal max filter and a
   box average keep that smooth); where the floor lifts both feet, the hips
   rise by the smaller lift instead of the knees bending.
3. **Hands**: each hand's free target is the copied wrist (the source's
   arm directions on the target's own bones, about its shoulder). Where the
   source has a hand close to the other hand, the head, the chest or the
   hips (within ``0.05-0.12`` x hips height, smoothstep), the target keeps
   that relation scaled by the hips-height ratio instead.

   Free targets at the source's shoulder-to-wrist and hip-to-ankle vectors
   scaled by whole-limb length ratios were tried first: over 16 clips x 8
   presets they raised Pen by 0.3% and Pen strict by 5% against copy (the
   hands of wide targets went into the thighs) and lowered Sem_sim by 2%;
   the copied free targets change neither, with the same foot skating cut.
4. **Two-bone IK** (``two_bone_ik``) on each leg and arm keeps the copied
   knee and elbow swivel and the foot and hand world orientation.

**Cuts** (``cuts``): a take often starts with a calibration pose somewhere
else (the root jumps metres in one frame). Contacts, pins and the hips
filters must not reach across such a jump (a pin held across it would drag
the foot metres and fold the legs to reach it), so the clip is split at its
cuts and each segment is retargeted on its own.

Joints outside the four limbs keep the copied rotations; chains that are not
mapped on both rigs are left as copied. Onto the source's own skeleton
(``k = 1``) every target equals the source position, so the result equals the
source wherever pinning does not act (i.e. where the source's own contacts
are still).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d, uniform_filter1d

from refm_opt import quaternion as quat
from refm_opt.canonical import SIDES
from refm_opt.errors import InputError
from refm_opt.kinematics import forward_kinematics, local_from_world, motion_world
from refm_opt.retarget.contacts import ContactConfig, clean_runs, detect_contacts, pin_offsets
from refm_opt.cuts import CUT_SPEED, cut_steps
from refm_opt.cuts import segments as cut_segments
from refm_opt.retarget.copy_init import copy_rotations
from refm_opt.retarget.root_placement import contact_clearance, foot_indices, root_from_hips, target_clearance
from refm_opt.rig import RigPair
from refm_opt.rig_measures import rest_leg_length
from refm_opt.retarget.two_bone_ik import Chain, apply_chain_deltas, solve_two_bone, subtree
from refm_opt.skeleton import Motion

FORWARD = np.array([0.0, 0.0, 1.0])  # the reference poses face +Z
UP = np.array([0.0, 1.0, 0.0])
HAND_ANCHORS = ("Head", "Spine2", "Hips")


@dataclass(frozen=True)
class IKOptions:
    """What the IK initialisation does beyond copy (all on by default)."""

    contacts: bool = True  # detect and pin foot contacts
    hands: bool = True  # hand targets by two-bone IK on the arms
    hand_relations: bool = True  # keep hand-hand / hand-head / hand-body proximity
    adjust_hips: bool = True  # raise the hips where both feet meet the floor, lower them where a foot is out of reach
    contact: ContactConfig = field(default_factory=ContactConfig)
    relation_radius: tuple[float, float] = (0.05, 0.12)  # x hips height: full weight within, none beyond
    cut_speed: float = CUT_SPEED  # leg lengths per second: a faster root step is a cut (``cuts``; see notes)

    def __post_init__(self) -> None:
        if len(self.relation_radius) != 2 or not 0 <= self.relation_radius[0] <= self.relation_radius[1]:
            raise InputError(f"relation_radius must be two fractions (full, none) with full <= none, "
                             f"got {self.relation_radius!r}")


def _chain(mapping, names: tuple[str, str, str]) -> Chain | None:
    idx = [mapping.rig_index(n) for n in names]
    return Chain(*idx) if min(idx) >= 0 else None


def _limb_length(ref_positions: np.ndarray, chains: list[Chain]) -> float:
    """Mean length (m) of root-middle plus middle-end over ``chains`` in a reference pose (J, 3)."""
    lengths = [np.linalg.norm(ref_positions[c.middle] - ref_positions[c.root])
               + np.linalg.norm(ref_positions[c.end] - ref_positions[c.middle]) for c in chains]
    return float(np.mean(lengths))


def _limb_pairs(pair: RigPair, names: tuple[str, str, str]) -> list[tuple[str, Chain, Chain]]:
    """(side, source chain, target chain) for each side whose chain is mapped on both rigs."""
    out = []
    for side in SIDES:
        full = tuple(side + n for n in names)
        cs, ct = _chain(pair.source.mapping, full), _chain(pair.target.mapping, full)
        if cs is not None and ct is not None:
            out.append((side, cs, ct))
    return out


def _ratio(pair: RigPair, limbs: list[tuple[str, Chain, Chain]]) -> float:
    """Target / source limb length (hips-height ratio without limbs)."""
    if not limbs:
        return pair.hips_ratio
    return (_limb_length(pair.target_ref.positions, [t for _, _, t in limbs])
            / _limb_length(pair.source_ref.positions, [s for _, s, _ in limbs]))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _pole_hint(pair: RigPair, world: np.ndarray, joint: int, direction: np.ndarray) -> np.ndarray:
    """``direction`` (reference pose, world) carried by the joint's world rotation change (T, 3)."""
    delta = quat.multiply(world[:, joint], quat.conjugate(pair.target_ref.world_rotations[joint]))
    return quat.rotate(delta, np.broadcast_to(direction, delta.shape[:-1] + (3,)))


class _Mapper:
    """Source positions to target space: ``x, z`` scaled by ``k``, heights about each joint's clearance."""

    def __init__(self, pair: RigPair, s_pos: np.ndarray, k: float):
        self.pair, self.s_pos, self.k = pair, s_pos, k

    def clearances(self, js: int, jt: int) -> tuple[float, float]:
        """(source, target) floor heights (m) of a joint: its 5th-percentile height and the target's rest one."""
        c_s = float(np.percentile(self.s_pos[:, js, 1], 5.0))
        return c_s, target_clearance(self.pair, [jt], c_s, self.k)

    def floor(self, js: int, jt: int) -> float:
        """Lowest height (m) the target joint may take: its rest height above the lowest rest vertex.

        Without a mesh the floor is unknown: the joint then goes no lower than the source's does (mapped).
        """
        c_s, c_t = self.clearances(js, jt)
        if self.pair.target.character is not None:
            return c_t
        return c_t + self.k * (float(self.s_pos[:, js, 1].min()) - c_s)

    def joint(self, js: int, jt: int) -> np.ndarray:
        """(T, 3) target-space trajectory of source joint ``js`` (target joint ``jt`` gives the clearance)."""
        c_s, c_t = self.clearances(js, jt)
        p = self.s_pos[:, js]
        return np.stack((self.k * p[:, 0], c_t + self.k * (p[:, 1] - c_s), self.k * p[:, 2]), axis=-1)


@dataclass(frozen=True)
class FootPlan:
    """One foot's ankle target (T, 3), metres, its final heel (ankle) and toe contact frames (T,) bool,
    how far (T,) m the floor heights lifted the target, and the toe's pin (T, 3), metres, with the weight
    (T,) in [0, 1] of aiming the foot at it (heel and toe both pinned: a flat foot)."""

    target: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    lift: np.ndarray
    toe_target: np.ndarray
    toe_aim: np.ndarray


def _plan_foot(pair: RigPair, mapper: _Mapper, side: str, cs: Chain, ct: Chain, t_pos: np.ndarray,
               fps: float, leg_s: float, options: IKOptions) -> FootPlan:
    """Ankle target of one leg: mapped source ankle, contact pins, floor heights.

    A heel contact frame where the pinned foot would push its toe through the floor is a heel-off
    (the foot rolls onto the toe): it leaves the heel contact, and the toe contact, if any, takes over.
    """
    free = mapper.joint(cs.end, ct.end)
    # Horizontally the free ankle is the copied one: the source's leg directions on the target's own thighs and
    # shins (each bone scaled by its own length) about the hips that follow the source scaled by k.
    free[:, [0, 2]] = t_pos[:, ct.end][:, [0, 2]]
    T = free.shape[0]
    floor_ankle = mapper.floor(cs.end, ct.end)
    toe_s, toe_t = pair.source.mapping.rig_index(side + "ToeBase"), pair.target.mapping.rig_index(side + "ToeBase")
    has_toe = toe_s >= 0 and toe_t >= 0
    floor_toe = mapper.floor(toe_s, toe_t) if has_toe else 0.0
    toe_offset = t_pos[:, toe_t] - t_pos[:, ct.end] if has_toe else np.zeros((T, 3))  # the IK keeps foot orientation
    heel = np.zeros(T, bool)
    toe = np.zeros(T, bool)
    target = free
    toe_target, toe_aim = free + toe_offset, np.zeros(T)
    if options.contacts:
        blend = max(1, int(round(options.contact.blend_s * fps)))
        heel = detect_contacts(mapper.s_pos[:, cs.end], fps, leg_s, options.contact)
        if has_toe:
            toe = detect_contacts(mapper.s_pos[:, toe_s], fps, leg_s, options.contact)
            for _ in range(2):  # heel-off frames leave the heel contact; their pins change once
                off_h, _ = pin_offsets(free, heel, floor_ankle, blend)
                rolled = heel & (free[:, 1] + off_h[:, 1] + toe_offset[:, 1] < floor_toe - 1e-4)
                if not rolled.any():
                    break
                heel = clean_runs(heel & ~rolled, max(1, int(round(options.contact.min_run_s * fps))))
        off_h, w_h = pin_offsets(free, heel, floor_ankle, blend)
        correction = w_h[:, None] * off_h
        if has_toe:
            off_t, w_t = pin_offsets(free + toe_offset, toe, floor_toe, blend)
            correction += ((1.0 - w_h) * w_t)[:, None] * off_t
            toe_target, toe_aim = free + toe_offset + off_t, w_h * w_t
        target = free + correction
    lift = np.maximum(floor_ankle - target[:, 1], 0.0)
    if has_toe:
        lift = np.maximum(lift, floor_toe - (target[:, 1] + toe_offset[:, 1]))
    target = target + lift[:, None] * UP
    return FootPlan(target, heel, toe, lift, toe_target, toe_aim)


def _hips_drop(t_pos: np.ndarray, legs: list[tuple[Chain, np.ndarray]], window: int) -> np.ndarray:
    """Smooth downward shift (T,) of the hips that brings every ankle target within reach of its leg (m)."""
    need = np.zeros(t_pos.shape[0])
    for ct, target in legs:
        a = t_pos[:, ct.root]
        length = (np.linalg.norm(t_pos[:, ct.middle] - a, axis=-1)
                  + np.linalg.norm(t_pos[:, ct.end] - t_pos[:, ct.middle], axis=-1))
        horiz2 = np.sum((target[:, [0, 2]] - a[:, [0, 2]]) ** 2, axis=-1)
        vertical = np.sqrt(np.maximum(length**2 - horiz2, 0.0))
        need = np.maximum(need, (a[:, 1] - target[:, 1]) - vertical)
    need = np.where(need > 1e-6, need, 0.0)  # a straight leg that just reaches needs no drop
    if not need.any():
        return need
    # A max filter then a narrower box average: smooth and never less than needed.
    return uniform_filter1d(maximum_filter1d(need, 2 * window + 1, mode="nearest"), window + 1, mode="nearest")


def _hand_targets(pair: RigPair, s_pos: np.ndarray, t_pos: np.ndarray, arms: list[tuple[str, Chain, Chain]],
                  options: IKOptions) -> dict[str, np.ndarray]:
    """Wrist target (T, 3) per side: the copied wrist, blended into close hand relations."""
    k_h = pair.hips_ratio
    free = {side: t_pos[:, ct.end].copy() for side, _, ct in arms}
    if not options.hand_relations:
        return free
    r_full, r_none = (r * pair.source_ref.hips_height for r in options.relation_radius)
    sm, tm = pair.source.mapping, pair.target.mapping
    hand_s = {side: s_pos[:, cs.end] for side, cs, _ in arms}
    out = {}
    for side, _, _ in arms:
        relations, weights = [], []
        for name in HAND_ANCHORS:
            a_s, a_t = sm.rig_index(name), tm.rig_index(name)
            if a_s >= 0 and a_t >= 0:
                rel = hand_s[side] - s_pos[:, a_s]
                relations.append(t_pos[:, a_t] + k_h * rel)
                weights.append(_smoothstep((r_none - np.linalg.norm(rel, axis=-1)) / (r_none - r_full)))
        other = [s for s in free if s != side]
        if other:
            rel = hand_s[side] - hand_s[other[0]]
            middle = 0.5 * (free[side] + free[other[0]])
            relations.append(middle + 0.5 * k_h * rel)
            weights.append(_smoothstep((r_none - np.linalg.norm(rel, axis=-1)) / (r_none - r_full)))
        if not relations:
            out[side] = free[side]
            continue
        w = np.stack(weights, axis=1)  # (T, R)
        total = w.sum(axis=1, keepdims=True)
        w = w / np.maximum(total, 1.0)
        out[side] = (1.0 - w.sum(axis=1, keepdims=True)) * free[side] + np.einsum("tr,trd->td", w, np.stack(relations, 1))
    return out


@dataclass(frozen=True)
class _CopiedBase:
    """What IK starts from (before the hips drop).

    rotations : (T, J, 4) copied target rotations; root : (T, 3) the mapped root (m);
    source_positions : (T, Js, 3) and target_positions : (T, J, 3) world joint positions (m);
    legs : (side, source chain, target chain) per mapped leg; plans : side -> FootPlan.
    """

    rotations: np.ndarray
    root: np.ndarray
    source_positions: np.ndarray
    target_positions: np.ndarray
    legs: list
    plans: dict


def _base(pair: RigPair, motion: Motion, options: IKOptions) -> _CopiedBase:
    """Copied rotations, the mapped root, the posed target and the foot plans (before the hips drop)."""
    src, tgt = pair.source, pair.target
    rotations = copy_rotations(pair, motion)
    s_pos, _ = motion_world(src.skeleton, motion)
    legs = _limb_pairs(pair, ("UpLeg", "Leg", "Foot"))
    k = _ratio(pair, legs)
    mapper = _Mapper(pair, s_pos, k)
    c_s = contact_clearance(s_pos, src.mapping)
    c_t = target_clearance(pair, foot_indices(tgt.mapping), c_s, k)
    hips_s = s_pos[:, src.mapping.rig_index("Hips")]
    # Standing maps to standing (the rest hips heights H), the vertical motion about it scales by k.
    h_s, h_t = pair.source_ref.hips_height, pair.target_ref.hips_height
    hips_t = np.stack((k * hips_s[:, 0], c_t + h_t + k * (hips_s[:, 1] - c_s - h_s), k * hips_s[:, 2]), axis=-1)
    root = root_from_hips(tgt.skeleton, tgt.mapping, rotations, hips_t)
    t_pos, _ = forward_kinematics(tgt.skeleton, rotations, root)
    leg_s = _limb_length(pair.source_ref.positions, [s for _, s, _ in legs]) if legs else pair.source_ref.hips_height
    plans = {side: _plan_foot(pair, mapper, side, cs, ct, t_pos, motion.fps, leg_s, options) for side, cs, ct in legs}
    return _CopiedBase(rotations, root, s_pos, t_pos, legs, plans)


def segments(pair: RigPair, motion: Motion, options: IKOptions = IKOptions()) -> list[tuple[int, int]]:
    """Half-open frame ranges of ``motion`` (source skeleton) between cuts (``cuts``, at ``options.cut_speed``)."""
    if motion.num_frames < 2:
        return [(0, motion.num_frames)]
    leg = rest_leg_length(pair.source.skeleton, pair.source.mapping)
    return cut_segments(cut_steps(motion.root_translation, motion.fps, leg, options.cut_speed))


def plan_feet(pair: RigPair, motion: Motion, options: IKOptions = IKOptions()) -> dict[str, FootPlan]:
    """The foot plan (ankle target, final heel and toe contacts) of each leg mapped on both rigs, by side."""
    parts = [_base(pair, motion.frames(a, b), options).plans for a, b in segments(pair, motion, options)]
    return {side: FootPlan(*(np.concatenate([getattr(p[side], f.name) for p in parts]) for f in fields(FootPlan)))
            for side in parts[0]}


def ik_retarget(pair: RigPair, motion: Motion, options: IKOptions = IKOptions()) -> Motion:
    """Retarget ``motion`` (on the source skeleton) onto the target skeleton: copy, then IK (module notes).

    Segments between cuts (``segments``) are retargeted apart.

    Returns
    -------
    Motion on ``pair.target.skeleton`` with the source's frames and fps.
    """
    parts = [_ik_segment(pair, motion.frames(a, b), options) for a, b in segments(pair, motion, options)]
    if len(parts) == 1:
        return parts[0]
    rotations = quat.sign_continuity(np.concatenate([p.rotations for p in parts]), axis=0)
    return Motion(rotations, np.concatenate([p.root_translation for p in parts]), motion.fps)


def _aim_feet(pair: RigPair, world: np.ndarray, root: np.ndarray, legs: list, plans: dict) -> np.ndarray:
    """World rotations (T, J, 4) with each foot turned about its ankle toward its toe pin, by its aim weight.

    While heel and toe are both in contact the ankle is pinned but the copied foot orientation would still
    slide the toe; the swing that turns the ankle-to-toe bone onto the pin holds it (``FootPlan.toe_aim``).
    """
    tskel = pair.target.skeleton
    aims = [(ct, pair.target.mapping.rig_index(side + "ToeBase"), plans[side]) for side, _, ct in legs
            if plans[side].toe_aim.any() and pair.target.mapping.rig_index(side + "ToeBase") >= 0]
    if not aims:
        return world
    pos, _ = forward_kinematics(tskel, local_from_world(tskel, world), root)
    out = world.copy()
    for ct, toe, plan in aims:
        ankle = pos[:, ct.end]
        swing = quat.between_vectors(pos[:, toe] - ankle, plan.toe_target - ankle)
        turn = quat.slerp(quat.identity((len(ankle),)), swing, plan.toe_aim)
        below = subtree(tskel, ct.end)
        out[:, below] = quat.multiply(turn[:, None], out[:, below])
    return out


def _ik_segment(pair: RigPair, motion: Motion, options: IKOptions) -> Motion:
    """``ik_retarget`` of a motion without cuts."""
    tskel = pair.target.skeleton
    base = _base(pair, motion, options)
    rotations, root, s_pos, t_pos, legs, plans = (base.rotations, base.root, base.source_positions,
                                                  base.target_positions, base.legs, base.plans)
    foot_targets = [(ct, plans[side].target) for side, _, ct in legs]
    if options.adjust_hips and foot_targets:
        window = max(1, int(round(options.contact.blend_s * motion.fps)))
        # Both feet lifted off the floor: the body was too low, so the hips rise by the smaller lift
        # (a min filter and a box average keep it smooth and never above either lift) ...
        both = np.min([plans[side].lift for side, _, _ in legs], axis=0) if len(legs) == 2 else np.zeros(len(root))
        rise = uniform_filter1d(minimum_filter1d(both, 2 * window + 1, mode="nearest"), window + 1, mode="nearest")
        root = root + rise[:, None] * UP
        t_pos = t_pos + rise[:, None, None] * UP
        # ... and drop where a foot target is out of reach.
        root = root - _hips_drop(t_pos, foot_targets, window)[:, None] * UP
    t_pos, world = forward_kinematics(tskel, rotations, root)
    for ct, target in foot_targets:
        hint = _pole_hint(pair, world, ct.middle, FORWARD)
        d_root, d_mid, _ = solve_two_bone(t_pos[:, ct.root], t_pos[:, ct.middle], t_pos[:, ct.end], target, hint)
        world = apply_chain_deltas(tskel, world, ct, d_root, d_mid)
    world = _aim_feet(pair, world, root, legs, plans)
    arms = _limb_pairs(pair, ("Arm", "ForeArm", "Hand"))
    if options.hands and arms:
        hand_targets = _hand_targets(pair, s_pos, t_pos, arms, options)
        for side, _, ct in arms:
            hint = _pole_hint(pair, world, ct.middle, -FORWARD)
            d_root, d_mid, _ = solve_two_bone(t_pos[:, ct.root], t_pos[:, ct.middle], t_pos[:, ct.end],
                                              hand_targets[side], hint)
            world = apply_chain_deltas(tskel, world, ct, d_root, d_mid)
    rotations = quat.sign_continuity(local_from_world(tskel, world), axis=0)
    return Motion(rotations, root, motion.fps)
