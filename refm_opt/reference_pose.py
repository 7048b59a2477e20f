"""Rest-pose alignment: a common T-pose reference for any rig.

Copying rotations between rigs is only meaningful relative to poses that
mean the same thing on both. For each rig we build a **reference pose**: the
rig's *base pose* (its rest/bind pose, or the first frame of its motion when
the rest pose is not a standing pose, e.g. BVH files whose zero pose has the
legs pointing up) turned to face +Z and then, bone by bone, swung by the
shortest arc so that every mapped bone points along its canonical T-pose
direction (spine and head up, arms and fingers sideways, legs down, feet
forward). The swings accumulate down the hierarchy: a bone first inherits
its parent's correction, then swings by the shortest arc, so twist is kept
relative to the parent as the rig defines it. Joints without a direction
child keep their nearest mapped ancestor's correction; joints the mapping
does not know keep their base local rotation.

Alignments (``ALIGNMENTS``, ``--align``; a pair's two references are made
alike, ``rig.prepare_pair``): ``swing`` is the reference described above.
``rest`` stops after the turn to face +Z, so the reference is the base pose
itself and a copy transfers each bone's rotation relative to its own rig's
rest: the report's plain rotation copy, generalised to rigs whose
bone-local axes differ (with equal rests and axes it *is* that copy); where
the two rests differ (arms lowered in one, an A-pose) it keeps that
difference in every frame. ``matched`` swings only the bones whose
directions in the two faced base poses differ by more than
``MATCH_TOLERANCE_DEG``: where the rests agree (a spine curve, arms a few
degrees off horizontal) it is the rotation copy, where they do not (an
A-pose against a T-pose) the swing. A base pose that is not a standing pose
(a zero pose with the legs up) means nothing to copy relative to, so a
pair with one gets ``swing`` references under every alignment
(``ReferencePose.align`` says which was made).

Canonical frame: +X is the character's left, +Y up, +Z forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.canonical import FINGERS, FOOT_JOINTS, SIDES, topology
from refm_opt.errors import InputError
from refm_opt.kinematics import forward_kinematics, local_from_world
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Motion, Skeleton

LEFT, UP, FORWARD = np.eye(3)
BASE_POLICIES = ("auto", "rest", "first")
ALIGNMENTS = ("swing", "rest", "matched")  # how a pair's references are made from their base poses (module notes)
MATCH_TOLERANCE_DEG = 15.0  # ``matched``: bones whose faced base directions differ by more than this are swung
DEFAULT_ALIGNMENT = "swing"  # chosen by ``evaluation.bench_align``'s rule (README, "How copying works")
# Bones that must have a length: the arm and leg chains.
LIMB_SEGMENTS = tuple(f"{s}{j}" for s in SIDES for j in ("UpLeg", "Leg", "Arm", "ForeArm"))


def _canonical_directions() -> dict[str, np.ndarray]:
    d = {"Spine": UP, "Spine1": UP, "Spine2": UP, "Neck": UP, "Head": UP}
    for side, sign in zip(SIDES, (1.0, -1.0)):
        for j in ("Shoulder", "Arm", "ForeArm", "Hand"):
            d[f"{side}{j}"] = sign * LEFT
        for f in FINGERS:
            for k in (1, 2, 3):
                d[f"{side}Hand{f}{k}"] = sign * LEFT
        d[f"{side}UpLeg"] = -UP
        d[f"{side}Leg"] = -UP
        d[f"{side}Foot"] = FORWARD
        d[f"{side}ToeBase"] = FORWARD
    return d


CANONICAL_DIRECTIONS = _canonical_directions()
# Preferred direction child per canonical joint (first one mapped on both rigs wins).
_PREFERRED_CHILD = {
    f"{s}Hand": [f"{s}HandMiddle1", f"{s}HandIndex1", f"{s}HandRing1", f"{s}HandPinky1"] for s in SIDES
} | {"Spine2": ["Neck"]}


@dataclass(frozen=True)
class ReferencePose:
    """A rig's T-pose reference.

    Attributes
    ----------
    world_rotations : (J, 4) float, reference world rotation per rig joint.
    local_rotations : (J, 4) float, the same as local rotations.
    positions : (J, 3) float, metres, reference joint positions (root at its base position).
    hips_height : float, metres, height of the hips above the lowest foot joint.
    forward_local : (3,) float, the hips' local axis that points forward (+Z) in the reference.
    base : str, ``"rest"`` or ``"first-frame"``: which pose it was built from.
    align : str, the alignment made (``ALIGNMENTS``; module notes).
    """

    world_rotations: np.ndarray
    local_rotations: np.ndarray
    positions: np.ndarray
    hips_height: float
    forward_local: np.ndarray
    base: str
    align: str = "swing"


def direction_children(a: RigMapping, b: RigMapping | None = None) -> dict[str, str]:
    """Canonical joint -> canonical child that defines its bone direction, mapped on ``a`` (and ``b``)."""
    topo = topology()
    out = {}
    for name in CANONICAL_DIRECTIONS:
        c = topo.index[name]
        prefs = _PREFERRED_CHILD.get(name, [topo.names[k] for k in topo.children[c]])
        for child in prefs:
            if a.rig_index(child) >= 0 and (b is None or b.rig_index(child) >= 0):
                out[name] = child
                break
    return out


def _body_frame(pos: np.ndarray, mapping: RigMapping) -> tuple[np.ndarray, np.ndarray]:
    """Up (3,) and left (3,) unit vectors of a posed rig (hips to head; right to left hip and shoulder)."""
    g = mapping.rig_index
    up = pos[g("Head")] - pos[g("Hips")]
    left = (pos[g("LeftUpLeg")] - pos[g("RightUpLeg")]) + (pos[g("LeftArm")] - pos[g("RightArm")])
    up = up / max(np.linalg.norm(up), 1e-12)
    left = left - np.dot(left, up) * up
    return up, left / max(np.linalg.norm(left), 1e-12)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def is_standing_pose(pos: np.ndarray, mapping: RigMapping, max_leg_angle_deg: float = 60.0) -> bool:
    """Whether joint positions (J, 3) stand upright (head above hips, Y up) with the legs down."""
    g = mapping.rig_index
    up, _ = _body_frame(pos, mapping)
    if np.dot(up, UP) < np.cos(np.deg2rad(60.0)):
        return False
    cos_max = np.cos(np.deg2rad(max_leg_angle_deg))
    return all(
        np.dot(_unit(pos[g(side + b)] - pos[g(side + a)]), -up) >= cos_max
        for side in SIDES
        for a, b in (("UpLeg", "Leg"), ("Leg", "Foot"))
    )


def is_t_pose(pos: np.ndarray, mapping: RigMapping, max_arm_angle_deg: float = 35.0) -> bool:
    """Whether joint positions (J, 3) are a standing T-pose: arms sideways within ``max_arm_angle_deg``."""
    if not is_standing_pose(pos, mapping):
        return False
    g = mapping.rig_index
    _, left = _body_frame(pos, mapping)
    cos_max = np.cos(np.deg2rad(max_arm_angle_deg))
    return all(
        np.dot(_unit(pos[g(side + b)] - pos[g(side + a)]), sign * left) >= cos_max
        for side, sign in zip(SIDES, (1.0, -1.0))
        for a, b in (("Arm", "ForeArm"), ("ForeArm", "Hand"))
    )


def choose_base_pose(
    skeleton: Skeleton, mapping: RigMapping, motion: Motion | None = None, policy: str = "auto"
) -> tuple[np.ndarray, np.ndarray, str]:
    """The pose a reference is built from: local rotations (J, 4), root position (3,), and its name.

    ``policy``: ``"rest"`` (the skeleton's rest/bind pose), ``"first"`` (frame 0
    of ``motion``) or ``"auto"``: frame 0 when the rest pose is not a standing
    pose but frame 0 is a T-pose (files that prepend a T-pose frame to a rig
    whose zero pose is not one), else the rest pose. The rest pose is the
    better base otherwise: its bone-local axes are the rig's own convention,
    so the shortest-arc swing to the T-pose keeps the twist the rig meant.
    """
    if policy not in BASE_POLICIES:
        raise ValueError(f"base pose policy must be one of {BASE_POLICIES}, got {policy!r}")
    rest = (skeleton.rest_rotations, skeleton.offsets[0], "rest")
    if policy == "first" and motion is None:
        raise ValueError("base pose 'first' needs a motion")
    if policy == "rest" or motion is None:
        return rest
    first = (motion.rotations[0], motion.root_translation[0], "first-frame")
    if policy == "first":
        return first
    if is_standing_pose(skeleton.rest_world[0], mapping):
        return rest
    pos, _ = forward_kinematics(skeleton, motion.rotations[:1], motion.root_translation[:1], None)
    return first if is_t_pose(pos[0], mapping) else rest


def _swing(d: np.ndarray, target: np.ndarray, flip_above_deg: float = 150.0) -> np.ndarray:
    """Rotation (4,) taking direction ``d`` onto ``target`` (3,).

    The shortest arc, except for nearly opposite directions (more than
    ``flip_above_deg`` apart), where that arc's axis is ill-defined: then a
    half turn about the body's forward axis (or up, for bones along forward)
    comes first, the shortest arc after it. Rigs whose zero pose points the
    legs up are flipped this way, keeping the character's front in front.
    """
    d = _unit(d)
    if np.dot(d, target) >= np.cos(np.deg2rad(flip_above_deg)):
        return quat.between_vectors(d, target)
    axis = FORWARD if abs(np.dot(d, FORWARD)) < 0.7 else UP
    flip = quat.from_axis_angle(axis, np.pi)
    return quat.multiply(quat.between_vectors(quat.rotate(flip, d), target), flip)


def faced_pose(skeleton: Skeleton, mapping: RigMapping, base_local: np.ndarray,
               base_root: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (J, 3) and world rotations (J, 4) of a base pose turned to face +Z (root kept in place)."""
    pos, wrot = forward_kinematics(skeleton, base_local[None], base_root[None], None)
    pos, wrot = pos[0], wrot[0]
    up, left = _body_frame(pos, mapping)
    if np.dot(up, UP) > np.cos(np.deg2rad(45.0)):
        # Y-up rig: turn about the vertical only, so a leaning rest spine stays as it is.
        fwd = np.cross(left, UP)
        body = quat.between_vectors(np.array([fwd[0], 0.0, fwd[2]]), FORWARD, fallback_axis=UP)
    else:
        fwd = np.cross(left, up)
        frame = np.stack((left, up, fwd), axis=1)  # columns: the rig's body axes
        body = quat.from_matrix(frame.T)
    return quat.rotate(body, pos - pos[0]) + pos[0], quat.multiply(body, wrot)


def swung_bones(source: tuple[np.ndarray, RigMapping], target: tuple[np.ndarray, RigMapping],
                directions: dict[str, str], align: str) -> frozenset[str] | None:
    """The canonical bones a pair's references swing under ``align`` (None: every bone; module notes).

    ``source`` and ``target``: (faced base positions (J, 3), mapping) of each rig (``faced_pose``).
    """
    if align not in ALIGNMENTS:
        raise InputError(f"unknown --align {align!r}; known: {', '.join(ALIGNMENTS)}")
    if align == "swing" or not all(is_standing_pose(pos, m) for pos, m in (source, target)):
        return None
    if align == "rest":
        return frozenset()
    (ps, ms), (pt, mt) = source, target
    cos_tol = np.cos(np.deg2rad(MATCH_TOLERANCE_DEG))
    swung = set()
    for name, child in directions.items():
        ds = _unit(ps[ms.rig_index(child)] - ps[ms.rig_index(name)])
        dt = _unit(pt[mt.rig_index(child)] - pt[mt.rig_index(name)])
        if np.dot(ds, dt) < cos_tol:
            swung.add(name)
    return frozenset(swung)


def reference_pose(
    skeleton: Skeleton,
    mapping: RigMapping,
    directions: dict[str, str],
    base_local: np.ndarray,
    base_root: np.ndarray,
    base_name: str = "rest",
    source: str | None = None,
    swung: frozenset[str] | None = None,
    align: str = "swing",
) -> ReferencePose:
    """Build the reference of a rig from a base pose (module notes): turned to face +Z, then each bone of
    ``swung`` (None: every one) swung onto its canonical T-pose direction.

    Parameters
    ----------
    skeleton, mapping : the rig and its canonical mapping.
    directions : canonical joint -> canonical direction child (``direction_children``).
    base_local : (J, 4) float, local rotations of the base pose.
    base_root : (3,) float, metres, root position of the base pose.
    source : the rig's file, for errors.
    swung : canonical joints whose bones are swung (``swung_bones``), None for all.
    align : the alignment's name, recorded in the result.

    Raises
    ------
    InputError when a bone used for alignment has zero length (whether swung or not).
    """
    topo = topology()
    pos, wrot = faced_pose(skeleton, mapping, base_local, base_root)

    J = skeleton.num_joints
    # Accumulated world correction per rig joint: a mapped joint first takes
    # its nearest mapped ancestor's correction (so it keeps its orientation
    # relative to that parent), then swings its own bone onto the canonical
    # direction by the shortest arc.
    correction = np.tile(quat.identity(), (J, 1))
    scale = max(float(np.ptp(pos, axis=0).max()), 1e-9)
    for c, name in enumerate(topo.names):
        j = mapping.to_rig[c]
        if j < 0:
            continue
        p = topo.parents[c]
        while p >= 0 and mapping.to_rig[p] < 0:
            p = topo.parents[p]
        inherited = correction[mapping.to_rig[p]] if p >= 0 else quat.identity()
        if name in directions:
            k = mapping.rig_index(directions[name])
            d = pos[k] - pos[j]
            if np.linalg.norm(d) < 1e-4 * scale and name not in LIMB_SEGMENTS:
                correction[j] = inherited  # a zero-length link (e.g. chest to neck): nothing to align
                continue
            if np.linalg.norm(d) < 1e-4 * scale:
                raise InputError(
                    f"zero-length bone from {skeleton.names[j]!r} to {skeleton.names[k]!r} "
                    f"(as {name} -> {directions[name]})",
                    source,
                    f"joint {skeleton.names[j]!r}",
                )
            if swung is None or name in swung:
                correction[j] = quat.multiply(_swing(quat.rotate(inherited, d), CANONICAL_DIRECTIONS[name]), inherited)
            else:
                correction[j] = quat.identity()  # kept at its faced base rotation, whatever its parent's swing
        else:
            correction[j] = inherited
    mapped = np.zeros(J, bool)
    mapped[mapping.to_rig[mapping.to_rig >= 0]] = True
    ref_world = np.empty((J, 4))
    for j in range(J):
        if mapped[j]:
            ref_world[j] = quat.multiply(correction[j], wrot[j])
        elif j == 0:
            ref_world[j] = wrot[0]
        else:
            ref_world[j] = quat.multiply(ref_world[skeleton.parents[j]], base_local[j])
    ref_local = local_from_world(skeleton, ref_world[None])[0]
    ref_pos, _ = forward_kinematics(skeleton, ref_local[None], base_root[None], None)
    ref_pos = ref_pos[0]
    g = mapping.rig_index
    feet = mapping.rig_indices(FOOT_JOINTS)
    hips_height = float(ref_pos[g("Hips"), 1] - ref_pos[feet, 1].min())
    if hips_height <= 1e-6:
        raise InputError("the hips are not above the feet in the reference pose", source)
    forward_local = quat.rotate(quat.conjugate(ref_world[g("Hips")]), FORWARD)
    return ReferencePose(ref_world, ref_local, ref_pos, hips_height, forward_local, base_name, align)
