"""E_pen, the vertex formulation (STaR / the report): sampled limb vertices behind the normal plane of
their nearest other-body vertex.

Set-up (once per character): ``query`` = up to ``n_query`` vertices sampled
(seeded) from the limbs and the head, away from the limb roots; ``reference``
= up to ``n_reference`` vertices sampled from the rest of the body, per
query group (the group's own vertices and its junction part excluded, as
in the strict metric).

Per frame and query vertex ``q`` with nearest reference vertex ``r`` (posed
by LBS, outward normal ``n_r``): depth ``d = (r - q) . n_r`` and
``E_pen = mean_{t, q} max(0, d)^2 / h^2`` with ``h`` the character height
(unit free). Correspondences are found numerically for the motion being
evaluated (so every line-search candidate gets an exact value); the
gradient treats them as fixed (an ICP-style linearisation).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.spatial import cKDTree

from refm_opt.canonical import topology
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character
from refm_opt.skinning import skin_with_normals, skin_weight_matrix, vertex_normals
from refm_opt.energy.symbolic import qmul, qrotate

_GROUPS = {"left_arm": ("LeftArm", "LeftForeArm", "LeftHand"), "right_arm": ("RightArm", "RightForeArm", "RightHand"),
           "left_leg": ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
           "right_leg": ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"), "head": ("Head",)}
_JUNCTION = {"left_arm": "LeftShoulder", "right_arm": "RightShoulder", "left_leg": "Hips", "right_leg": "Hips",
             "head": "Neck"}


def _vertex_canonical_joint(character: Character, mapping: RigMapping) -> np.ndarray:
    """Canonical joint name of each vertex's dominant skin joint (nearest mapped ancestor)."""
    sk = character.skeleton
    names = topology().names
    canon = [""] * sk.num_joints
    for c, j in enumerate(mapping.to_rig):
        if j >= 0:
            canon[j] = names[c]
    for j in range(sk.num_joints):
        if not canon[j]:
            p = sk.parents[j]
            canon[j] = canon[p] if p >= 0 else "Hips"
    dominant = character.skin_joints[np.arange(character.num_vertices), np.argmax(character.skin_weights, axis=1)]
    return np.array(canon, dtype=object)[dominant]


def _in_group(names: np.ndarray, group: str) -> np.ndarray:
    side = "Left" if group.startswith("left") else "Right" if group.startswith("right") else ""
    if group == "head":
        return np.array([n.startswith("Head") for n in names])
    kind = "Arm" if group.endswith("arm") else "Leg"
    if kind == "Arm":
        return np.array([n.startswith(side) and n[len(side):].startswith(("Arm", "ForeArm", "Hand")) for n in names])
    return np.array([n.startswith(side) and n[len(side):].startswith(("UpLeg", "Leg", "Foot", "Toe")) for n in names])


class PenetrationTerm:
    """E_pen of one character (see module notes): samples, CasADi function, NumPy twin."""

    def __init__(self, character: Character, mapping: RigMapping, n_query: int = 400, n_reference: int = 3000,
                 root_radius: float = 0.35, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.character = character
        sk = character.skeleton
        names = _vertex_canonical_joint(character, mapping)
        rest = character.vertices
        rest_pos = sk.rest_world[0]
        used = np.zeros(character.num_vertices, bool)
        used[character.faces.ravel()] = True
        self.height = float(np.ptp(rest[:, 1]))
        queries, groups, refs = [], [], []
        group_list = [g for g in _GROUPS if all(mapping.rig_index(n) >= 0 for n in _GROUPS[g][:1])]
        per_group = max(1, n_query // len(group_list))
        for g in group_list:
            member = _in_group(names, g) & used
            root = mapping.rig_index(_GROUPS[g][0])
            child = mapping.rig_index(_GROUPS[g][1]) if len(_GROUPS[g]) > 1 else mapping.rig_index("Neck")
            length = np.linalg.norm(rest_pos[child] - rest_pos[root])
            far = np.linalg.norm(rest - rest_pos[root], axis=1) > root_radius * length
            cand = np.flatnonzero(member & far)
            if cand.size == 0:
                continue
            queries.append(rng.choice(cand, size=min(per_group, cand.size), replace=False))
            groups.append(np.full(queries[-1].size, len(refs)))
            ref = np.flatnonzero(used & ~member & (names != _JUNCTION[g]))
            refs.append(rng.choice(ref, size=min(n_reference, ref.size), replace=False))
        self.query = np.concatenate(queries)
        self.query_group = np.concatenate(groups)
        self.references = refs  # per group index
        self.all_ids = np.unique(np.concatenate([self.query] + refs))
        self.rest_normals = vertex_normals(character.vertices, character.faces)
        W = skin_weight_matrix(character)
        self.weights = np.asarray(W[self.all_ids].todense() if hasattr(W, "todense") else W[self.all_ids])
        self._slot = {int(v): k for k, v in enumerate(self.all_ids)}
        self._function = None

    def correspondences(self, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
        """Nearest reference vertex id (T, Q) of every query sample, posed by (T, J, 4) rotations and (T, 3) root."""
        pos, rot = forward_kinematics(self.character.skeleton, rotations, root)
        verts, _ = skin_with_normals(self.character, pos, rot, self.rest_normals, self.all_ids)
        slot = np.array([self._slot[int(v)] for v in self.query])
        out = np.empty((rotations.shape[0], self.query.size), np.int64)
        for g, ref in enumerate(self.references):
            qs = np.flatnonzero(self.query_group == g)
            rs = np.array([self._slot[int(v)] for v in ref])
            for t in range(rotations.shape[0]):
                _, i = cKDTree(verts[t, rs]).query(verts[t, slot[qs]])
                out[t, qs] = ref[i]
        return out

    def value_numpy(self, rotations: np.ndarray, root: np.ndarray, pairs: np.ndarray | None = None) -> float:
        """NumPy twin: E_pen of (T, J, 4) rotations, (T, 3) root, with ``pairs`` (T, Q) (default: refreshed)."""
        if pairs is None:
            pairs = self.correspondences(rotations, root)
        pos, rot = forward_kinematics(self.character.skeleton, rotations, root)
        verts, normals = skin_with_normals(self.character, pos, rot, self.rest_normals)
        T = rotations.shape[0]
        q = verts[:, self.query]
        r = verts[np.arange(T)[:, None], pairs]
        n = normals[np.arange(T)[:, None], pairs]
        depth = np.einsum("tqd,tqd->tq", r - q, n)
        return float(np.mean(np.maximum(depth, 0.0) ** 2) / self.height**2)

    def function(self, T: int) -> ca.Function:
        """``E_pen(Q (4J, T), R (3, T), Wr (Q, J*T), vr (3Q, T), nr (3Q, T)) -> value`` with the pairs as inputs.

        ``Wr`` stacks, frame by frame, the skin weights of each query's reference vertex; ``vr`` and
        ``nr`` their rest positions and rest normals.
        """
        if self._function is not None and self._function[0] == T:  # built once per clip length
            return self._function[1]
        sk = self.character.skeleton
        J, Qn = sk.num_joints, self.query.size
        rest_pos, rest_rot = sk.rest_world
        q = ca.SX.sym("q", 4 * J)
        root = ca.SX.sym("root", 3)
        wr = ca.SX.sym("wr", Qn, J)
        vr = ca.SX.sym("vr", 3 * Qn)
        nr = ca.SX.sym("nr", 3 * Qn)
        # FK: world rotation and position of every joint, then each joint's rest->posed transform.
        pos, rot = [root], [q[0:4]]
        for j in range(1, J):
            p = int(sk.parents[j])
            rot.append(qmul(rot[p], q[4 * j:4 * j + 4]))
            pos.append(pos[p] + qrotate(rot[p], ca.DM(sk.offsets[j])))
        cols = []
        for j in range(J):
            conj = ca.DM([rest_rot[j, 0], -rest_rot[j, 1], -rest_rot[j, 2], -rest_rot[j, 3]])
            d = qmul(rot[j], conj)
            R = ca.horzcat(*[qrotate(d, ca.DM(e)) for e in np.eye(3)])  # 3x3
            t = pos[j] - ca.mtimes(R, ca.DM(rest_pos[j]))
            cols.append(ca.vertcat(ca.reshape(R, 9, 1), t))
        A = ca.horzcat(*cols).T  # (J, 12): columns of R (column-major) then t
        wq = ca.DM(self.weights[[self._slot[int(v)] for v in self.query]])
        vq = self.character.vertices[self.query]
        Bq, Br = ca.mtimes(wq, A), ca.mtimes(wr, A)  # (Q, 12)
        total = 0
        for k in range(Qn):
            Rq = ca.reshape(Bq[k, 0:9], 3, 3)
            Rr = ca.reshape(Br[k, 0:9], 3, 3)
            pq = ca.mtimes(Rq, ca.DM(vq[k])) + Bq[k, 9:12].T
            pr = ca.mtimes(Rr, vr[3 * k:3 * k + 3]) + Br[k, 9:12].T
            nn = ca.mtimes(Rr, nr[3 * k:3 * k + 3])
            depth = ca.dot(pr - pq, nn) / ca.norm_2(nn)
            total += ca.fmax(depth, 0) ** 2
        frame = ca.Function("pen_frame", [q, root, wr, vr, nr], [total])
        Qs, Rs = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("R", 3, T)
        Ws, Vs, Ns = ca.MX.sym("Wr", Qn, J * T), ca.MX.sym("vr", 3 * Qn, T), ca.MX.sym("nr", 3 * Qn, T)
        per = frame.map(T)(Qs, Rs, Ws, Vs, Ns)
        value = ca.sum2(per) / (T * Qn * self.height**2)
        f = ca.Function("E_pen", [Qs, Rs, Ws, Vs, Ns], [value, ca.gradient(value, Qs)],
                        ["Q", "R", "Wr", "vr", "nr"], ["E_pen", "grad_Q"])
        self._function = (T, f)
        return f

    def pair_inputs(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Wr (Q, J*T), vr (3Q, T), nr (3Q, T)) for correspondences (T, Q)."""
        T, Qn = pairs.shape
        W = skin_weight_matrix(self.character)
        dense = np.asarray(W.todense()) if hasattr(W, "todense") else W
        wr = dense[pairs]  # (T, Q, J)
        vr = self.character.vertices[pairs].reshape(T, 3 * Qn).T
        nr = self.rest_normals[pairs].reshape(T, 3 * Qn).T
        return np.concatenate(list(wr), axis=1), vr, nr
