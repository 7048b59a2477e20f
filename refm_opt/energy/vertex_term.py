"""E_pen, the vertex formulation (STaR / the report): sampled limb vertices behind the normal plane of
their nearest other-body vertex.

Set-up (once per character, regions from ``refm_opt.body_regions``):
``query`` = up to ``n_query`` vertices sampled (seeded) from the limbs and
the head, away from the limb roots; a pool of
``n_reference`` vertices sampled from the whole body, of which each query
group uses those outside the group and its junction part (as in the strict
metric).

Per frame and query vertex ``q`` with nearest reference vertex ``r`` (posed
by LBS, outward normal ``n_r``, of the rest mesh welded by position as in the metric): depth
``d = (r - q) . n_r`` and
``E_pen = mean_{t, q} max(0, d) / h`` with ``h`` the character height: the
mean penetration depth as a fraction of the height (unit free). As in the
strict metric, a pair whose reference vertex lies on the open border of the
group's reference surface (the ring left where the group and its junction
part are cut away, on the mesh welded by position) counts zero: there the
normal test's sign says nothing about contact, and such pairs would bend a
head or an arm away from a surface it does not touch. Correspondences are
found numerically for the motion being evaluated (so every line-search candidate gets an exact value); the
gradient treats them as fixed (an ICP-style linearisation).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from refm_opt.body_regions import GROUP_JUNCTION, PARTS, QUERY_GROUPS, ROOT_RADIUS, body_regions
from refm_opt.energy.nearest import FramePoints
from refm_opt.energy.joint_transforms import JointTransformMap, apply_columns, joint_transforms_symbolic, point_gradient
from refm_opt.energy.pen_protocol import InlineEvaluation
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character
from refm_opt.skinning import BlendSkinner, dense_weight_rows, open_border, welded, welded_vertex_normals

SLOTS_KEPT = 4  # the line search's three candidates and the current point


class VertexPenetrationTerm(InlineEvaluation):
    """E_pen of one character (see module notes): samples, CasADi function, NumPy twin.

    Shapes: T frames, J joints, N query samples, S sampled vertices (queries and references); ``Q`` is the
    clip's (4J, T) rotation matrix of the CasADi Functions, as everywhere in ``energy``.
    """

    def __init__(self, character: Character, mapping: RigMapping, n_query: int = 400, n_reference: int = 3000,
                 root_radius: float = ROOT_RADIUS, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.character = character
        regions = body_regions(character, mapping)
        rest = character.vertices
        used = np.zeros(character.num_vertices, bool)
        used[character.faces.ravel()] = True
        self.height = character.height
        queries, groups, refs, borders = [], [], [], []
        weld = welded(rest)
        # One reference pool for all groups, so few vertices need skinning.
        pool = rng.choice(np.flatnonzero(used), size=min(n_reference, int(used.sum())), replace=False)
        pool_mask = np.zeros(character.num_vertices, bool)
        pool_mask[pool] = True
        per_group = max(1, n_query // len(QUERY_GROUPS))
        for g in QUERY_GROUPS:
            member = regions.mask(g) & used
            far = (np.linalg.norm(rest - regions.root_positions[g], axis=1)
                   > root_radius * regions.root_bone_lengths[g])
            cand = np.flatnonzero(member & far)
            if cand.size == 0:
                continue
            queries.append(rng.choice(cand, size=min(per_group, cand.size), replace=False))
            groups.append(np.full(queries[-1].size, len(refs)))
            junction = regions.parts == PARTS.index(GROUP_JUNCTION[g])
            refs.append(np.flatnonzero(pool_mask & ~member & ~junction))
            borders.append(open_border(character.faces, used & ~member & ~junction, weld))
        self.query = np.concatenate(queries)
        self.query_group = np.concatenate(groups)
        self.references = refs  # per group index
        self.border = np.stack(borders)  # (G, V) bool: on the open border of each group's reference surface
        self.all_ids = np.unique(np.concatenate([self.query] + refs))
        self.rest_normals = welded_vertex_normals(character.vertices, character.faces, weld)  # as the Pen metric
        self._sample_skinner = BlendSkinner(character, vertex_ids=self.all_ids)
        self._skinner = BlendSkinner(character, self.rest_normals)
        self.weights = dense_weight_rows(character, self.all_ids)  # (S, J)
        # Position of each query / reference vertex among the sampled vertices ``all_ids``.
        self._query_slot = np.searchsorted(self.all_ids, self.query)
        self._ref_slots = [np.searchsorted(self.all_ids, ref) for ref in self.references]
        # Per query group: its queries' positions among ``self.query`` and their sample slots.
        self._group_queries = [np.flatnonzero(self.query_group == g) for g in range(len(refs))]
        self._group_query_slots = [self._query_slot[qs] for qs in self._group_queries]
        self._function = None  # (T, symbolic E_pen) built once per clip length
        self.transform_map = JointTransformMap(character.skeleton)
        self.neighbour_time_s = 0.0  # accumulated correspondence search time
        self._recent_slots: dict = {}  # posed-samples key -> nearest slots, the last SLOTS_KEPT searches

    def correspondences(self, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
        """Nearest reference vertex id (T, N) of every query sample, posed by (T, J, 4) rotations and (T, 3) root."""
        pos, rot = forward_kinematics(self.character.skeleton, rotations, root)
        verts = self._sample_skinner.vertices(pos, rot)
        return self.all_ids[self._nearest_slots(verts, remember=False)]

    def counted(self, pairs: np.ndarray) -> np.ndarray:
        """(T, N) float: 1 where a pair (T, N) of query and reference vertex ids counts, 0 where the reference
        vertex lies on the open border of the query's group's reference surface (module notes)."""
        return (~self.border[self.query_group, pairs]).astype(float)

    def value_numpy(self, rotations: np.ndarray, root: np.ndarray, pairs: np.ndarray | None = None) -> float:
        """NumPy twin: E_pen of (T, J, 4) rotations, (T, 3) root, with ``pairs`` (T, N) (default: refreshed)."""
        if pairs is None:
            pairs = self.correspondences(rotations, root)
        pos, rot = forward_kinematics(self.character.skeleton, rotations, root)
        verts, normals = self._skinner.vertices_and_normals(pos, rot)
        T = rotations.shape[0]
        q = verts[:, self.query]
        r = verts[np.arange(T)[:, None], pairs]
        n = normals[np.arange(T)[:, None], pairs]
        depth = np.einsum("tqd,tqd->tq", r - q, n)
        return float(np.mean(np.maximum(depth, 0.0) * self.counted(pairs)) / self.height)

    def _nearest_slots(self, posed: np.ndarray, remember: bool = True) -> np.ndarray:
        """(T, N) sample slot of each query's nearest reference, for posed samples (T, S, 3), per query group.

        The last few results are kept by input (``remember``): the solver evaluates the gradient at the
        line-search candidate it accepted, whose correspondences were just found.
        """
        key = posed.tobytes()
        if key in self._recent_slots:
            return self._recent_slots[key]
        t0 = time.perf_counter()
        points = FramePoints(posed)
        pslot = np.empty((posed.shape[0], self.query.size), np.int64)
        for qs, q_slots, rs in zip(self._group_queries, self._group_query_slots, self._ref_slots):
            pslot[:, qs] = rs[points.nearest(q_slots, rs)]
        self.neighbour_time_s += time.perf_counter() - t0
        if not remember:
            return pslot
        self._recent_slots[key] = pslot
        while len(self._recent_slots) > SLOTS_KEPT:
            self._recent_slots.pop(next(iter(self._recent_slots)))
        return pslot

    def value_and_gradient(self, rotations: np.ndarray, root: np.ndarray,
                           need_gradient: bool = True) -> tuple[float, np.ndarray | None, np.ndarray]:
        """E_pen, dE_pen/drotations (T, J, 4) and the pairs (T, N) at (T, J, 4) rotations and (T, 3) root.

        Correspondences are refreshed for these rotations (``energy.nearest``, per frame and query group); the
        gradient holds them fixed (``need_gradient=False``: value and pairs only, gradient None). Value and
        gradient with respect to the joint transforms are computed in NumPy, then pulled back to the
        rotations through a reverse-mode CasADi function of forward kinematics.
        """
        T, J = rotations.shape[:2]
        A = self.transform_map.transforms(rotations, root)
        skin = self.weights  # (S, J) for the sampled vertices (self.all_ids)
        # Blended transforms of the samples (T, S, 12), one GEMM; R column-major, so R v = sum_b R[:, b] v_b.
        B = (skin @ A.transpose(1, 0, 2).reshape(J, T * 12)).reshape(-1, T, 12).transpose(1, 0, 2)
        vs = self.character.vertices[self.all_ids]
        posed = apply_columns(B, vs) + B[..., 9:]
        qslot = self._query_slot
        pslot = self._nearest_slots(posed)
        pairs = self.all_ids[pslot]
        ti = np.arange(T)[:, None]
        pq = posed[:, qslot]
        pr = posed[ti, pslot]
        nrest = self.rest_normals[self.all_ids][pslot]  # (T, N, 3)
        n = apply_columns(B[ti, pslot], nrest)
        nlen = np.linalg.norm(n, axis=-1, keepdims=True)
        nh = n / np.maximum(nlen, 1e-12)
        diff = pr - pq
        depth = np.einsum("tqd,tqd->tq", diff, nh)
        scale = 1.0 / (T * self.query.size * self.height)
        counted = self.counted(pairs)
        value = float(np.sum(np.maximum(depth, 0.0) * counted) * scale)
        if not need_gradient:
            return value, None, pairs
        gd = (depth > 0) * counted * scale  # dE/ddepth (T, N)
        g_pr = gd[..., None] * nh  # dE/dpr
        g_pq = -g_pr
        g_n = gd[..., None] * (diff - depth[..., None] * nh) / np.maximum(nlen, 1e-12)
        # Back to the joint transforms: p = R v + t and n = R n_rest with R, t blended by the samples' weights.
        g_q = point_gradient(g_pq, np.broadcast_to(vs[qslot], pq.shape))  # (T, N, 12)
        g_r = point_gradient(g_pr, vs[pslot])
        g_r[..., :9] += point_gradient(g_n, nrest)[..., :9]  # the normal sees the linear part only
        gA = np.matmul(skin[qslot].T, g_q) + np.matmul(skin[pslot].transpose(0, 2, 1), g_r)  # (T, J, 12)
        return value, self.transform_map.pullback(rotations, root, gA), pairs

    def function(self, T: int) -> ca.Function:
        """``E_pen(Q (4J, T), R (3, T), Wr (N, J*T), vr (3N, T), nr (3N, T), cr (N, T)) -> value`` with the pairs
        as inputs.

        ``Wr`` stacks, frame by frame, the skin weights of each query's reference vertex; ``vr`` and
        ``nr`` their rest positions and rest normals; ``cr`` whether each pair counts (``counted``).
        """
        if self._function is not None and self._function[0] == T:  # built once per clip length
            return self._function[1]
        sk = self.character.skeleton
        J, n_query = sk.num_joints, self.query.size
        rest_pos, rest_rot = sk.rest_world
        q = ca.SX.sym("q", 4 * J)
        root = ca.SX.sym("root", 3)
        wr = ca.SX.sym("wr", n_query, J)
        vr = ca.SX.sym("vr", 3 * n_query)
        nr = ca.SX.sym("nr", 3 * n_query)
        cr = ca.SX.sym("cr", n_query)
        A = joint_transforms_symbolic(sk, q, root)  # (J, 12)
        wq = ca.DM(self.weights[self._query_slot])
        vq = self.character.vertices[self.query]
        Bq, Br = ca.mtimes(wq, A), ca.mtimes(wr, A)  # (N, 12)
        total = 0
        for k in range(n_query):
            Rq = ca.reshape(Bq[k, 0:9], 3, 3)
            Rr = ca.reshape(Br[k, 0:9], 3, 3)
            pq = ca.mtimes(Rq, ca.DM(vq[k])) + Bq[k, 9:12].T
            pr = ca.mtimes(Rr, vr[3 * k:3 * k + 3]) + Br[k, 9:12].T
            nn = ca.mtimes(Rr, nr[3 * k:3 * k + 3])
            depth = ca.dot(pr - pq, nn) / ca.norm_2(nn)
            total += cr[k] * ca.fmax(depth, 0)
        frame = ca.Function("pen_frame", [q, root, wr, vr, nr, cr], [total])
        Qs, Rs = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("R", 3, T)
        Ws, Vs, Ns = ca.MX.sym("Wr", n_query, J * T), ca.MX.sym("vr", 3 * n_query, T), ca.MX.sym("nr", 3 * n_query, T)
        Cs = ca.MX.sym("cr", n_query, T)
        per = frame.map(T)(Qs, Rs, Ws, Vs, Ns, Cs)
        value = ca.sum2(per) / (T * n_query * self.height)
        f = ca.Function("E_pen", [Qs, Rs, Ws, Vs, Ns, Cs], [value, ca.gradient(value, Qs)],
                        ["Q", "R", "Wr", "vr", "nr", "cr"], ["E_pen", "grad_Q"])
        self._function = (T, f)
        return f

    def pair_inputs(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Wr (N, J*T), vr (3N, T), nr (3N, T), cr (N, T)) for correspondences (T, N)."""
        T, n_query = pairs.shape
        wr = dense_weight_rows(self.character, pairs.ravel()).reshape(T, n_query, -1)  # (T, N, J)
        vr = self.character.vertices[pairs].reshape(T, 3 * n_query).T
        nr = self.rest_normals[pairs].reshape(T, 3 * n_query).T
        return np.concatenate(list(wr), axis=1), vr, nr, self.counted(pairs).T
