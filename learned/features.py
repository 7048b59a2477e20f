"""What the semantic encoder and the refinement field see: body-joint features of a motion window,
invariant to heading and place.

Both read the 22 canonical body joints (``BODY_JOINTS``), whatever the
rig: a joint the rig lacks takes its nearest mapped ancestor's position.
Positions come from forward kinematics (NumPy for data, torch for the
differentiable E_sem path; both give the same numbers).

**The body's own features** (``window_features``, the refinement field's
input). Per window of frames ``P`` (T, 22, 3) in metres, with ``s`` the
character's mean leg length (hip to knee to ankle, from the rest pose) and
``G`` the rotation about +Y that turns the facing direction at the window's
first frame (``cross(left hip - right hip, up)``) onto +Z:

- ``rel``: ``G (P_j - P_hips) / s``: the pose (3);
- ``dir``: ``G`` times the unit bone direction from the parent (3), and for
  the hips ``G (P_hips(t) - P_hips(0)) / s``, the root path (3);
- ``vel``: ``G (P_j(t+1) - P_j(t)) * fps / s``, world velocity in leg
  lengths per second (3; the last frame repeats the one before).

The condition (the rest skeleton) per joint: the rest ``rel`` (turned to the
rest pose's own heading) and the rest bone length over ``s`` (4). Heading
and horizontal place change no feature, so no canonicaliser is needed in
front of the models.

**The standard body's features** (``standard_body_features``, the semantic
encoder's input): the same three features, which no body's proportions
change. The pose is rebuilt from the observed unit bone directions with
fixed bone lengths (``STANDARD_BONES``, in leg lengths), and ``rel`` and
``vel`` are taken on the rebuilt pose (``vel`` adds the hips' world
velocity). The bones from the pelvis (to the spine and thighs) and from the
chest (to the neck and clavicles) are fixed offsets whose directions differ
between rigs: they take standard directions (``STANDARD_OFFSETS``) in the
pelvis and chest frames, which are built from those bones' own unit
directions. A bone of zero rest length (a joint the rig lacks, which sits
on its ancestor) takes the direction of its first body child, so a rig
without Spine1 or a neck still spans the standard spine. The root path and
velocity are over the longer leg's length ``h`` (a copy scales the root by
the hips height, which stands on the longer leg), and the heading comes
from the thighs' unit directions. There is no rest condition: a copy of a
motion onto any body with the same bone directions gives the same
features, so the encoder need not read an unseen body.
"""

from __future__ import annotations

import numpy as np
import torch

from refm_opt.canonical import topology
from refm_opt.kinematics import joint_positions
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.resample import resampled_length
from refm_opt.skeleton import Motion, Skeleton

BODY_JOINTS = tuple(n for n, g in zip(topology().names, topology().groups) if g == "body")
BODY_PARENTS = tuple(-1 if topology().parents[topology().index[n]] < 0
                     else BODY_JOINTS.index(topology().names[topology().parents[topology().index[n]]])
                     for n in BODY_JOINTS)
FEATURES = 9  # rel, dir, vel
CONDITION_FEATURES = 4  # rest rel, rest bone length
ENCODER_FPS = 60.0
ENCODER_INPUTS = "standard-body-1"  # what an encoder checkpoint reads (``standard_body_features``); others are refused
_LEGS = (("LeftUpLeg", "LeftLeg", "LeftFoot"), ("RightUpLeg", "RightLeg", "RightFoot"))
# Bone length (from the parent) of each body joint on the standard body, in leg lengths: the MPFB2
# average preset's proportions, made symmetric.
STANDARD_BONES = {
    "Hips": 0.0, "Spine": 0.13, "Spine1": 0.13, "Spine2": 0.15, "Neck": 0.22, "Head": 0.07,
    "LeftShoulder": 0.20, "LeftArm": 0.16, "LeftForeArm": 0.30, "LeftHand": 0.30,
    "RightShoulder": 0.20, "RightArm": 0.16, "RightForeArm": 0.30, "RightHand": 0.30,
    "LeftUpLeg": 0.14, "LeftLeg": 0.49, "LeftFoot": 0.51, "LeftToeBase": 0.175,
    "RightUpLeg": 0.14, "RightLeg": 0.49, "RightFoot": 0.51, "RightToeBase": 0.175,
}
# The bones from a joint with several body children are fixed offsets in that joint's frame, whose
# directions differ between rigs: on the standard body each is its unit direction in the frame of the
# pelvis (Hips) or the chest (Spine2), +X the body's left, +Y up, +Z forward (the same preset's rest).
STANDARD_OFFSETS = {
    "Spine": (0.0, 0.999, 0.05), "LeftUpLeg": (0.90, -0.43, -0.105), "RightUpLeg": (-0.90, -0.43, -0.105),
    "Neck": (0.0, 0.991, 0.135), "LeftShoulder": (0.375, 0.90, 0.21), "RightShoulder": (-0.375, 0.90, 0.21),
}
_OFFSET_JOINTS = torch.as_tensor([BODY_JOINTS.index(n) for n in STANDARD_OFFSETS])
# Parent of each body joint (the hips its own: its bone has zero length), as an index tensor.
_PARENT_INDEX = torch.as_tensor([max(p, 0) for p in BODY_PARENTS])
# First body child of each body joint (itself for a leaf), where a zero-length bone takes its direction.
_FIRST_CHILD = tuple(next((c for c, p in enumerate(BODY_PARENTS) if p == j), j) for j in range(len(BODY_PARENTS)))


def _standard_chains() -> torch.Tensor:
    """(22, 22) float64: entry (j, k) is bone k's standard length where joint k is joint j or one of its
    ancestors (below the hips), else 0; times the unit bone directions it gives the standard pose."""
    A = torch.zeros(len(BODY_JOINTS), len(BODY_JOINTS), dtype=torch.float64)
    for j in range(len(BODY_JOINTS)):
        k = j
        while k > 0:
            A[j, k] = STANDARD_BONES[BODY_JOINTS[k]]
            k = BODY_PARENTS[k]
    return A


_STANDARD_CHAINS = _standard_chains()
_HIP_L, _HIP_R = BODY_JOINTS.index("LeftUpLeg"), BODY_JOINTS.index("RightUpLeg")


def body_rig_joints(skeleton: Skeleton, mapping: RigMapping) -> np.ndarray:
    """Rig joint index (22,) per body joint; a missing joint takes its nearest mapped ancestor's."""
    canon = topology()
    out = np.empty(len(BODY_JOINTS), dtype=np.int64)
    for b, name in enumerate(BODY_JOINTS):
        c = canon.index[name]
        while mapping.to_rig[c] < 0 and canon.parents[c] >= 0:
            c = canon.parents[c]
        if mapping.to_rig[c] < 0:
            raise ValueError(f"rig has no joint for canonical {name!r} nor any of its ancestors")
        out[b] = mapping.to_rig[c]
    return out


def body_positions(skeleton: Skeleton, mapping: RigMapping, motion: Motion) -> np.ndarray:
    """World positions (T, 22, 3), metres, of the body joints of ``motion`` on its rig."""
    return joint_positions(skeleton, motion, body_rig_joints(skeleton, mapping))


def rest_body_positions(skeleton: Skeleton, mapping: RigMapping) -> np.ndarray:
    """Rest-pose positions (22, 3), metres, of the body joints."""
    return skeleton.rest_world[0][body_rig_joints(skeleton, mapping)]


def _leg_lengths(rest: torch.Tensor) -> torch.Tensor:
    """Hip-knee-ankle length (B, 2) of each leg (left, right) of rest body positions (B, 22, 3)."""
    return torch.stack([torch.linalg.norm(rest[:, idx[1:]] - rest[:, idx[:-1]], dim=-1).sum(-1)
                        for idx in ([BODY_JOINTS.index(n) for n in chain] for chain in _LEGS)], dim=-1)


def leg_length(rest: torch.Tensor) -> torch.Tensor:
    """Mean hip-knee-ankle length (B,) of rest body positions (B, 22, 3)."""
    return torch.clamp(_leg_lengths(rest).mean(dim=-1), min=1e-3)


def _safe_unit(v: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    return v / torch.sqrt(torch.sum(v * v, dim=-1, keepdim=True) + eps**2)


def _heading(P0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(fx, fz) (B,), the unit facing direction on the ground of frame positions (B, 22, 3): ``cross(left hip, +Y)``."""
    return _facing(P0[:, _HIP_L] - P0[:, _HIP_R])


def _facing(left: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(fx, fz) (B,), the unit facing direction on the ground, ``cross(left, +Y)``, of vectors (B, 3) to the left."""
    fx, fz = -left[:, 2], left[:, 0]
    n = torch.sqrt(fx * fx + fz * fz + 1e-12)
    return fx / n, fz / n


def _turn(v: torch.Tensor, fx: torch.Tensor, fz: torch.Tensor) -> torch.Tensor:
    """Vectors (B, ..., 3) turned about +Y so that the facing direction (fx, 0, fz) becomes +Z."""
    shape = (-1,) + (1,) * (v.dim() - 2)
    fx, fz = fx.reshape(shape), fz.reshape(shape)
    x, y, z = v.unbind(-1)
    return torch.stack([fz * x - fx * z, y, fx * x + fz * z], dim=-1)


def window_features(P: torch.Tensor, rest: torch.Tensor, fps: float,
                    canonical: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Features of windows of body positions (see module notes).

    Parameters
    ----------
    P : (B, T, 22, 3) tensor, metres, world positions (Y up).
    rest : (B, 22, 3) tensor, metres, rest positions of the same rigs.
    fps : frames per second of ``P``.
    canonical : turn the motion features to the first frame's heading (False: left in the world's axes,
        the field's ablation without the canonicaliser).

    Returns
    -------
    features : (B, T, 22, 9) tensor
    condition : (B, 22, 4) tensor
    """
    B, T = P.shape[:2]
    s = leg_length(rest)[:, None, None, None]  # (B, 1, 1, 1)
    fx, fz = _heading(P[:, 0]) if canonical else (torch.zeros(B, dtype=P.dtype), torch.ones(B, dtype=P.dtype))
    rot = lambda v: _turn(v, fx, fz)
    hips = P[:, :, :1]
    rel = rot(P - hips) / s
    bones = _safe_unit(rot(P - P[:, :, _PARENT_INDEX]), 1e-4 * s)
    path = rot(hips - P[:, :1, :1]) / s
    direction = torch.cat([path, bones[:, :, 1:]], dim=2)
    if T > 1:
        vel = torch.diff(P, dim=1)
        vel = torch.cat([vel, vel[:, -1:]], dim=1)
    else:
        vel = torch.zeros_like(P)
    vel = rot(vel) * fps / s
    features = torch.cat([rel, direction, vel], dim=-1)
    s_rest = s[:, 0]  # (B, 1, 1)
    rest_rel = _turn(rest - rest[:, :1], *_heading(rest)) / s_rest
    rest_len = torch.linalg.norm(rest - rest[:, _PARENT_INDEX], dim=-1, keepdim=True) / s_rest
    return features, torch.cat([rest_rel, rest_len], dim=-1)


def _effective_directions(bones: torch.Tensor, rest: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Unit bone directions (B, T, 22, 3) with each zero-length rest bone's replaced by its first body child's
    (followed down while the child's is zero too); ``rest`` (B, 22, 3), ``s`` (B,) leg lengths."""
    degenerate = torch.linalg.norm(rest - rest[:, _PARENT_INDEX], dim=-1) < 1e-3 * s[:, None]  # (B, 22)
    degenerate[:, 0] = False
    child = torch.as_tensor(_FIRST_CHILD)
    source = torch.arange(len(BODY_PARENTS)).expand_as(degenerate)
    while True:  # down a chain of missing joints to the first one present (a leaf stays itself)
        step = torch.where(torch.gather(degenerate, 1, source), child[source], source)
        if torch.equal(step, source):
            break
        source = step
    index = source[:, None, :, None].expand(-1, bones.shape[1], -1, 3)
    return torch.gather(bones, 2, index)


def _frame(lateral: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) whose columns are the body's left (along ``lateral``), up (``up`` made
    orthogonal to it) and forward axes, from vectors (..., 3)."""
    eps = torch.as_tensor(1e-12, dtype=lateral.dtype)
    x = _safe_unit(lateral, eps)
    z = _safe_unit(torch.cross(x, up, dim=-1), eps)
    return torch.stack([x, torch.cross(z, x, dim=-1), z], dim=-1)


def longer_leg(rest: torch.Tensor) -> torch.Tensor:
    """Hip-knee-ankle length (B,) of the longer leg of rest body positions (B, 22, 3): the scale a copy gives
    the root path (the hips height of ``refm_opt.retarget.copy_init`` stands on the longer leg), without
    relying on the rest pose standing upright."""
    return torch.clamp(_leg_lengths(rest).max(dim=-1).values, min=1e-3)


def standard_body_features(P: torch.Tensor, rest: torch.Tensor, fps: float) -> torch.Tensor:
    """The semantic encoder's features (B, T, 22, 9) on the standard body (see module notes).

    Parameters
    ----------
    P : (B, T, 22, 3) tensor, metres, world positions (Y up).
    rest : (B, 22, 3) tensor, metres, rest positions of the same rigs (which bones have zero length, and
        the longer leg's length ``h`` that scales the root's path and velocity).
    fps : frames per second of ``P``.
    """
    T = P.shape[1]
    s, h = leg_length(rest), longer_leg(rest)[:, None, None, None]
    bones = _effective_directions(_safe_unit(P - P[:, :, _PARENT_INDEX], 1e-4 * s[:, None, None, None]), rest, s)
    unit = lambda name: bones[:, :, BODY_JOINTS.index(name)]  # noqa: E731
    fx, fz = _facing((unit("LeftUpLeg") - unit("RightUpLeg"))[:, 0])
    rot = lambda v: _turn(v, fx, fz)  # noqa: E731
    # Each frame from its offsets' unit directions, which no bone's length changes.
    frames = {"Hips": _frame(unit("LeftUpLeg") - unit("RightUpLeg"), unit("Spine")),
              "Spine2": _frame(unit("LeftShoulder") - unit("RightShoulder"), unit("Neck"))}
    offsets = torch.stack([frames[BODY_JOINTS[BODY_PARENTS[BODY_JOINTS.index(name)]]]
                           @ torch.as_tensor(offset, dtype=P.dtype) for name, offset in STANDARD_OFFSETS.items()], dim=2)
    bones = bones.index_copy(2, _OFFSET_JOINTS, offsets)
    # Each joint's place is the sum of the standard bones from the hips down to it.
    pose = rot(torch.einsum("jk,btkc->btjc", _STANDARD_CHAINS.to(P.dtype), bones))  # (B, T, 22, 3), hips at 0
    hips = P[:, :, :1]
    direction = torch.cat([rot(hips - P[:, :1, :1]) / h, rot(bones[:, :, 1:])], dim=2)
    if T > 1:
        vel = torch.diff(rot(hips) / h + pose, dim=1)
        vel = torch.cat([vel, vel[:, -1:]], dim=1) * fps
    else:
        vel = torch.zeros_like(P)
    return torch.cat([pose, direction, vel], dim=-1)


def resample_frames(P: torch.Tensor, fps: float, target_fps: float = ENCODER_FPS) -> torch.Tensor:
    """Linear resampling (differentiable) of positions (T, ...) from ``fps`` to ``target_fps`` over the same span."""
    T = P.shape[0]
    if T < 2 or abs(fps - target_fps) < 1e-9:
        return P
    n = resampled_length(T, fps, target_fps)  # refm_opt.resample's count, so both sides agree on the frames
    t = torch.arange(n, dtype=P.dtype) * (fps / target_fps)
    i0 = torch.clamp(t.floor().long(), max=T - 2)
    w = (t - i0.to(P.dtype)).reshape((n,) + (1,) * (P.dim() - 1))
    return P[i0] * (1 - w) + P[i0 + 1] * w


def window_starts(T: int, size: int) -> list[int]:
    """Starts of the windows of ``size`` frames tiling ``T`` frames (the last one ends at T; one if T <= size)."""
    if T <= size:
        return [0]
    starts = list(range(0, T - size + 1, size))
    if starts[-1] != T - size:
        starts.append(T - size)
    return starts


def clip_windows(P: torch.Tensor, size: int) -> torch.Tensor:
    """Windows (W, min(T, size), 22, 3) of positions (T, 22, 3), tiled by ``window_starts``."""
    starts = window_starts(P.shape[0], size)
    n = min(P.shape[0], size)
    return torch.stack([P[a:a + n] for a in starts])


def torch_forward_positions(skeleton: Skeleton, joints: np.ndarray, rotations: torch.Tensor,
                            root: torch.Tensor) -> torch.Tensor:
    """Differentiable world positions (T, len(joints), 3) of rig ``joints`` (skeleton offsets).

    ``rotations`` (T, J, 4) local wxyz quaternions (normalised here), ``root`` (T, 3) metres.
    Only the ancestors of ``joints`` are computed, level by level.
    """
    parents = skeleton.parents
    need = set()
    for j in joints:
        j = int(j)
        while j >= 0 and j not in need:
            need.add(j)
            j = int(parents[j])
    depth = {}
    for j in sorted(need):  # parents come before children
        depth[j] = 0 if parents[j] < 0 else depth[int(parents[j])] + 1
    order = sorted(need)
    slot = {j: k for k, j in enumerate(order)}
    q = rotations[:, order]
    R = _quat_to_matrix(q / torch.linalg.norm(q, dim=-1, keepdim=True))  # (T, n, 3, 3) of the needed joints
    offsets = torch.tensor(np.array(skeleton.offsets), dtype=rotations.dtype)
    T = rotations.shape[0]
    world_R: dict[int, torch.Tensor] = {}
    world_p: dict[int, torch.Tensor] = {}
    for level in range(max(depth.values()) + 1):
        js = [j for j in order if depth[j] == level]
        if level == 0:  # the root (joint 0) sits at ``root``
            world_R[0], world_p[0] = R[:, slot[0]], root
            continue
        ps = [int(parents[j]) for j in js]
        PR = torch.stack([world_R[p] for p in ps], 1)  # (T, n, 3, 3)
        Pp = torch.stack([world_p[p] for p in ps], 1)
        pos = Pp + torch.sum(PR * offsets[js][None, :, None, :], dim=-1)
        rot = _matmul3(PR, R[:, [slot[j] for j in js]])
        for k, j in enumerate(js):
            world_R[j], world_p[j] = rot[:, k], pos[:, k]
    return torch.stack([world_p[int(j)] for j in joints], 1).reshape(T, len(joints), 3)


def _matmul3(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Products (..., 3, 3) of 3x3 matrices by broadcasting (faster than batched matmul for tiny matrices)."""
    return torch.sum(A[..., :, :, None] * B[..., None, :, :], dim=-2)


def _quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of unit wxyz quaternions (..., 4)."""
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(q.shape[:-1] + (3, 3))


def rig_inputs(skeleton: Skeleton, mapping: RigMapping) -> tuple[np.ndarray, torch.Tensor]:
    """Body rig joints (22,) and their rest positions (22, 3) as float32 tensor."""
    return body_rig_joints(skeleton, mapping), torch.as_tensor(rest_body_positions(skeleton, mapping), dtype=torch.float32)
