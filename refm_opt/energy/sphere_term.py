"""E_pen, the sphere-proxy formulation: spheres fitted inside the target mesh per bone, overlap of pairs.

Fitting (once per character, rest pose): each body bone (spine chain, neck,
head, upper arm, forearm, hand, thigh, shin, foot) is cut into slices about
``spacing`` long; the slice's centre is the centroid of the vertices whose
dominant skin joint is the bone's joint; the sphere's radius is the centre's
distance to the mesh (libigl winding-number signed distance; centres that
fall outside the mesh move onto the bone). Torso slices get two more
spheres left and right of the centre, so that the wide torso is covered.
Each sphere is attached to its bone's joint and moves with its rest-to-posed
transform.

Pairs: spheres of different bones that neither share a joint nor overlap in
the rest pose (contact that the character already has, e.g. the armpit).
All pairs are evaluated for every motion (cheap: a few thousand distances
per frame), so the active set is always exact.

``E_pen = 1/(T h) sum_t sum_pairs max(0, r_i + r_j - |c_i - c_j|)``: summed
overlap depth per frame as a fraction of the height ``h``. Smooth almost
everywhere; the gradient flows through ``JointTransformMap``.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from refm_opt import quaternion as quat

from refm_opt.canonical import SIDES, topology
from refm_opt.energy.joint_transforms import JointTransformMap, apply_columns, point_gradient
from refm_opt.energy.pen_protocol import InlineEvaluation
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character

TORSO_BONES = (("Hips", "Spine"), ("Spine", "Spine1"), ("Spine1", "Spine2"), ("Spine2", "Neck"))
BONES = TORSO_BONES + (("Neck", "Head"), ("Head", "HeadTop_End")) + tuple(
    (side + a, side + b) for side in SIDES for a, b in (
        ("Arm", "ForeArm"), ("ForeArm", "Hand"), ("Hand", "HandMiddle1"),
        ("UpLeg", "Leg"), ("Leg", "Foot"), ("Foot", "ToeBase")))


@dataclass(frozen=True)
class SphereSet:
    """Spheres in the rest pose: centres (N, 3) m, radii (N,) m, the rig joint (N,) and bone index (N,) of each."""

    centres: np.ndarray
    radii: np.ndarray
    joints: np.ndarray
    bones: np.ndarray


def _owner_canonical(character: Character, mapping: RigMapping) -> np.ndarray:
    """(J,) canonical index of each rig joint, or of its nearest mapped ancestor (-1 above the hips)."""
    sk = character.skeleton
    owner = np.full(sk.num_joints, -1, np.int64)
    for c, j in enumerate(mapping.to_rig):
        if j >= 0:
            owner[j] = c
    for j in range(sk.num_joints):
        if owner[j] < 0 and sk.parents[j] >= 0:
            owner[j] = owner[sk.parents[j]]
    return owner


def fit_spheres(character: Character, mapping: RigMapping, spacing: float = 0.06) -> SphereSet:
    """Spheres inside the rest mesh along the mapped body bones (see module notes)."""
    topo = topology()
    sk = character.skeleton
    rest = sk.rest_world[0]
    V, F = character.vertices.astype(float), character.faces.astype(np.int64)
    dominant = character.skin_joints[np.arange(character.num_vertices), np.argmax(character.skin_weights, axis=1)]
    vertex_owner = _owner_canonical(character, mapping)[dominant]
    left, right = mapping.rig_index("LeftUpLeg"), mapping.rig_index("RightUpLeg")
    lateral = rest[left] - rest[right] if left >= 0 and right >= 0 else np.array([1.0, 0.0, 0.0])
    lateral = lateral / max(np.linalg.norm(lateral), 1e-12)
    centres, joints, bones, fallback = [], [], [], []
    for b, (name, child) in enumerate(BONES):
        j, k = mapping.rig_index(name), mapping.rig_index(child)
        if j < 0 or k < 0:
            continue
        a, e = rest[j], rest[k]
        axis = e - a
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            continue
        members = V[vertex_owner == topo.index[name]]
        s = (members - a) @ axis / length**2 if members.size else np.zeros(0)
        n = max(1, int(round(length / spacing)))
        for i in range(n):
            lo, hi = i / n, (i + 1) / n
            sl = members[(s >= lo) & (s < hi)]
            on_bone = a + 0.5 * (lo + hi) * axis
            centre = sl.mean(axis=0) if len(sl) >= 4 else on_bone
            wide = (name, child) in TORSO_BONES and len(sl) >= 4
            half = 0.5 * float(np.ptp(sl @ lateral)) if wide else 0.0
            for offset in ((0.0, 0.5, -0.5) if wide else (0.0,)):
                centres.append(centre + offset * half * lateral)
                fallback.append(on_bone)
                joints.append(j)
                bones.append(b)
    centres = np.array(centres)
    sd, _, _, _ = igl.signed_distance(centres, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)
    outside = sd > 0
    if outside.any():  # a centroid outside the mesh (a curved slice): use the bone point instead
        centres[outside] = np.array(fallback)[outside]
        sd, _, _, _ = igl.signed_distance(centres, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)
    radii = np.where(sd < 0, -sd, 0.0)
    keep = radii > 1e-3
    return SphereSet(centres[keep], radii[keep], np.array(joints)[keep], np.array(bones)[keep])


def _bone_pairs_allowed() -> np.ndarray:
    """(B, B) bool: bones that share no joint (not the same, not chained)."""
    ends = [{a, b} for a, b in BONES]
    n = len(BONES)
    ok = np.ones((n, n), bool)
    for i in range(n):
        for j in range(n):
            ok[i, j] = i != j and not (ends[i] & ends[j])
    return ok


class SpherePenetrationTerm(InlineEvaluation):
    """E_pen of one character by sphere proxies (module notes); same interface as ``VertexPenetrationTerm``."""

    def __init__(self, character: Character, mapping: RigMapping, spacing: float = 0.06):
        self.character = character
        self.spheres = fit_spheres(character, mapping, spacing)
        self.height = character.height
        s = self.spheres
        allowed = _bone_pairs_allowed()[s.bones[:, None], s.bones[None, :]]
        d = np.linalg.norm(s.centres[:, None] - s.centres[None], axis=-1)
        apart = d > s.radii[:, None] + s.radii[None]  # no rest-pose contact
        i, j = np.nonzero(np.triu(allowed & apart, 1))
        self.pairs = np.stack((i, j), axis=1)  # (P, 2)
        self.transform_map = JointTransformMap(character.skeleton)

    def posed_centres(self, transforms: np.ndarray) -> np.ndarray:
        """(T, N, 3) sphere centres for joint transforms (T, J, 12)."""
        B = transforms[:, self.spheres.joints]
        return apply_columns(B, self.spheres.centres) + B[..., 9:]

    def overlaps(self, centres: np.ndarray) -> np.ndarray:
        """(T, P) overlap depth (m, negative when apart) of every pair for posed centres (T, N, 3)."""
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        d = np.linalg.norm(centres[:, i] - centres[:, j], axis=-1)
        return self.spheres.radii[i] + self.spheres.radii[j] - d

    def value_numpy(self, rotations: np.ndarray, root: np.ndarray) -> float:
        """NumPy twin (plain FK, no transforms): E_pen of (T, J, 4) rotations and (T, 3) root."""
        sk = self.character.skeleton
        pos, rot = forward_kinematics(sk, rotations, root)
        rest_pos, rest_rot = sk.rest_world
        j = self.spheres.joints
        local = quat.rotate(quat.conjugate(rest_rot[j]), self.spheres.centres - rest_pos[j])  # in joint frames
        centres = pos[:, j] + quat.rotate(rot[:, j], np.broadcast_to(local, (rotations.shape[0],) + local.shape))
        return float(np.maximum(self.overlaps(centres), 0.0).sum(axis=1).mean() / self.height)

    def value_and_gradient(self, rotations: np.ndarray, root: np.ndarray,
                           need_gradient: bool = True) -> tuple[float, np.ndarray | None, np.ndarray]:
        """E_pen, dE_pen/drotations (T, J, 4) (None unless ``need_gradient``) and the (T, P) active pair mask."""
        T = rotations.shape[0]
        A = self.transform_map.transforms(rotations, root)
        c = self.posed_centres(A)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        diff = c[:, i] - c[:, j]
        d = np.linalg.norm(diff, axis=-1)
        overlap = self.spheres.radii[i] + self.spheres.radii[j] - d
        active = overlap > 0
        scale = 1.0 / (T * self.height)
        value = float(np.sum(np.where(active, overlap, 0.0)) * scale)
        if not need_gradient:
            return value, None, active
        unit = diff / np.maximum(d, 1e-12)[..., None]
        g_ci = -(active * scale)[..., None] * unit  # d overlap / d c_i = -(c_i - c_j) / d
        g_c = np.zeros_like(c)
        np.add.at(g_c, (slice(None), i), g_ci)
        np.add.at(g_c, (slice(None), j), -g_ci)
        g_sphere = point_gradient(g_c, np.broadcast_to(self.spheres.centres, c.shape))  # (T, N, 12)
        gA = np.zeros_like(A)
        np.add.at(gA, (slice(None), self.spheres.joints), g_sphere)
        return value, self.transform_map.pullback(rotations, root, gA), active
