"""Self-penetration rate (Pen), after STaR and the ReFM report's appendix.

Definition (standard Pen): pose the mesh by linear blend skinning; for each
query group (each arm with its hand, each leg, the head; see
``body_regions``) and each of its vertices ``q``, take the nearest vertex
``r`` of the rest of the body; ``q`` penetrates when ``(r - q) . n_r > 0``,
``n_r`` the posed outward normal at ``r``. Pen = penetrating query vertices
/ (T x query vertices).

Choices:

- Normals: area-weighted vertex normals of the rest mesh welded by
  position (vertices split along a UV seam share the normal of all the faces
  around them), turned by each vertex's blended skinning matrix and
  renormalised (no per-frame mesh normals: cheaper, and equal up to the
  skinning's shear).
- Vertices used by no triangle are left out of both sets.
- **Strict** variant: the open ring where a limb meets the torso makes the
  sign random for limb vertices far from the body. Strict Pen (a) skips query
  vertices within ``query_radius`` x (root bone length) of the group's root
  joint (shoulder, hip, head joint; rest pose), (b) ignores the reference
  vertices of the part adjacent to the group's root (the clavicle's skin for
  an arm: the armpit; the hips' for a leg: the groin; the neck's for the
  head; ``body_regions.GROUP_JUNCTION``), and (c) does not count a hit whose
  nearest reference vertex lies on the open border of the remaining
  reference surface (edges used by one triangle only, on the mesh welded by
  position: a UV seam is not a border). The denominator is T x the strict
  query vertices.
- **Limb** Pen: the standard test with the arm (hand included) and leg
  query groups only, as STaR scores it; the head group is left out, whose
  hits are mostly the chin against the neck following head pitch, not
  contact. Denominator: T x the limb query vertices. On a mesh without a
  head group it equals Pen. Limb Pen and strict Pen are the headline figures.
- Every result carries the character's rest-pose floor (every variant on
  the rest pose), since a character can score above zero standing still.

Speed: per query group, one box hierarchy over its reference vertices
(``evaluation.point_hierarchy``: topology from the rest pose, boxes refitted
every frame) gives every query point its standard and its strict nearest
vertex in one descent, started from the point's answers of the previous
frame. The frames of a clip are shared by two forked worker processes, and
a long clip is posed and searched ``FRAME_CHUNK`` frames at a time (bounded
memory); the workers take spans of ``TASK_FRAMES`` frames as they get free.
On exact ties (duplicate vertices at UV seams, which share a position and a
normal) the lower vertex id wins. ``penetration_naive`` is a brute-force
reference with the same definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from refm_opt.body_regions import GROUP_JUNCTION, PARTS, QUERY_GROUPS, ROOT_RADIUS, BodyRegions, body_regions
from refm_opt.chunks import frame_chunks
from refm_opt.kinematics import motion_world
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.processes import fork_available
from refm_opt.progress import progress_bar
from refm_opt.skeleton import Character, Motion
from refm_opt.skinning import BlendSkinner, open_border, skin_with_normals, welded, welded_vertex_normals

from evaluation.point_hierarchy import PointHierarchy

LIMB_GROUPS = ("left_arm", "right_arm", "left_leg", "right_leg")  # the query groups of limb Pen
TASK_FRAMES = 32  # frames per task of the forked workers (two skinning chunks)


@dataclass(frozen=True)
class PenConfig:
    """Strict variant: query vertices this close to the group root (fraction of its root bone length) are skipped."""

    query_radius: float = ROOT_RADIUS


@dataclass(frozen=True)
class GroupSets:
    """Vertex index sets of one query group."""

    query: np.ndarray  # (Q,) standard query vertices
    strict_query: np.ndarray  # (Q,) bool: kept by the strict variant
    parts: list[int]  # reference parts (indices into PARTS): every part outside the group
    junction: int  # the part the strict variant ignores (index into PARTS)
    border: np.ndarray  # (V,) bool: on the open border of the strict reference surface


@dataclass(frozen=True)
class PenResult:
    """Pen, strict Pen and limb Pen over a clip, per frame, and the rest-pose floors."""

    pen: float
    pen_strict: float
    pen_limb: float
    per_frame: np.ndarray  # (T,)
    per_frame_strict: np.ndarray  # (T,)
    per_frame_limb: np.ndarray  # (T,)
    rest_pen: float
    rest_pen_strict: float
    rest_pen_limb: float
    penetrating: np.ndarray | None = field(default=None, repr=False)  # (T, V) bool if requested
    penetrating_strict: np.ndarray | None = field(default=None, repr=False)  # (T, V) bool: strict Pen's hits
    lowest: np.ndarray | None = field(default=None, repr=False)  # (T,) m, height of the lowest posed vertex
    # (T, N) int if requested: per query point (``PenetrationMetric.query_ids`` order) the nearest reference
    # vertex of a standard-Pen hit, -1 where the point does not penetrate.
    hit_reference: np.ndarray | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        """JSON-ready scalars."""
        return {"pen_limb": self.pen_limb, "pen_strict": self.pen_strict, "pen": self.pen,
                "rest_pen_limb": self.rest_pen_limb, "rest_pen_strict": self.rest_pen_strict, "rest_pen": self.rest_pen}


class PenetrationMetric:
    """Pen of motions on one character: regions, index sets and normals computed once.

    Parameters
    ----------
    character : the skinned target.
    mapping : its canonical mapping.
    config : strict-variant radius.
    workers : processes that share the frames of a clip (forked; 1 runs in this process).
    """

    def __init__(self, character: Character, mapping: RigMapping, config: PenConfig = PenConfig(), workers: int = 2):
        self.workers = workers
        self.character = character
        self.mapping = mapping
        self.config = config
        self.regions: BodyRegions = body_regions(character, mapping)
        weld = welded(character.vertices)
        self.rest_normals = welded_vertex_normals(character.vertices, character.faces, weld)
        self.skinner = BlendSkinner(character, self.rest_normals)
        used = np.zeros(character.num_vertices, bool)
        used[character.faces.ravel()] = True
        self.groups: dict[str, GroupSets] = {}
        rest = character.vertices
        self.part_index = [np.flatnonzero((self.regions.parts == k) & used) for k in range(len(PARTS))]
        for g in QUERY_GROUPS:
            in_g = self.regions.mask(g) & used
            query = np.flatnonzero(in_g)
            if query.size == 0:
                continue
            root = self.regions.root_positions[g]
            length = self.regions.root_bone_lengths[g]
            strict_q = np.linalg.norm(rest[query] - root, axis=1) > config.query_radius * length
            junction = PARTS.index(GROUP_JUNCTION[g])
            parts = [k for k, idx in enumerate(self.part_index) if idx.size and not in_g[idx[0]]]
            strict_ref = used & ~in_g & (self.regions.parts != junction)
            self.groups[g] = GroupSets(query, strict_q, parts, junction, open_border(character.faces, strict_ref, weld))
        # Flat arrays over all groups' query points, in group order.
        sets = list(self.groups.values())
        self.query_ids = np.concatenate([s.query for s in sets])  # (N,) vertex id of every query point
        self.query_group_index = np.concatenate([np.full(s.query.size, g) for g, s in enumerate(sets)])  # into groups
        self._strict_query = np.concatenate([s.strict_query for s in sets])
        self._limb_query = np.isin(self.query_group_index, [k for k, g in enumerate(self.groups) if g in LIMB_GROUPS])
        self._borders = np.stack([s.border for s in sets])
        self._query_slices = np.cumsum([0] + [s.query.size for s in sets])
        # Per group, a hierarchy over its reference vertices (every part outside it), the junction's flagged.
        self._hierarchies = []
        for s in sets:
            reference = np.sort(np.concatenate([self.part_index[k] for k in s.parts] or [np.zeros(0, np.int64)]))
            self._hierarchies.append(PointHierarchy(rest, reference, self.regions.parts[reference] == s.junction))
        self._rest_result = None
        self.rest_floor()  # also compiles the search here, before any fork (each worker would compile it again)

    @property
    def num_query(self) -> tuple[int, int, int]:
        """Query vertex counts (standard, strict, limb)."""
        return (sum(s.query.size for s in self.groups.values()),
                sum(int(s.strict_query.sum()) for s in self.groups.values()),
                int(self._limb_query.sum()))

    def _starts(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per group, the hierarchy positions each query point's search starts from (none yet): the standard
        and the strict nearest, (Q,) each; ``_frame`` leaves each frame's answers there for the next."""
        return [(np.full(s.query.size, -1, np.int64), np.full(s.query.size, -1, np.int64))
                for s in self.groups.values()]

    def _frame(self, posed: np.ndarray, t: int, normals: np.ndarray, starts: list, hits: np.ndarray | None,
               strict_hits: np.ndarray | None = None) -> tuple[int, int, int]:
        """Penetrating counts (standard, strict, limb) of frame ``t`` of posed vertices (V, T', 3, vertex-major)
        with that frame's normals (V, 3; any length: only signs are used), the searches started from
        ``starts`` (``_starts``, updated); fills ``hits`` (N,) and ``strict_hits`` (N,) bool if given."""
        verts = posed[:, t]
        q = verts[self.query_ids]
        near = np.empty(q.shape[0], np.int64)
        near_s = np.empty(q.shape[0], np.int64)
        for g, (hierarchy, sets) in enumerate(zip(self._hierarchies, self.groups.values())):
            a, b = self._query_slices[g], self._query_slices[g + 1]
            near[a:b], near_s[a:b] = hierarchy.nearest(posed, t, sets.query, *starts[g])
        safe = np.maximum(near_s, 0)
        side_s = np.einsum("nd,nd->n", verts[safe] - q, normals[safe]) > 0
        pen_s = side_s & (near_s >= 0) & self._strict_query & ~self._borders[self.query_group_index, safe]
        # The standard test: the strict one's side where both have the same nearest vertex (most points).
        other = np.flatnonzero(near != near_s)
        side = side_s.copy()
        side[other] = np.einsum("nd,nd->n", verts[near[other]] - q[other], normals[near[other]]) > 0
        pen = side & (near >= 0)  # -1: no reference at all
        if hits is not None:
            hits[:] = np.where(pen, near, -1)
        if strict_hits is not None:
            strict_hits[:] = pen_s
        return int(pen.sum()), int(pen_s.sum()), int(np.count_nonzero(pen & self._limb_query))

    def evaluate_world(self, positions: np.ndarray, world_rotations: np.ndarray, keep_flags: bool = False) -> PenResult:
        """Pen of posed joints (T, J, 3) and (T, J, 4); ``keep_flags`` keeps the hits (``penetrating``,
        ``penetrating_strict``, ``hit_reference``).

        Frames are split between ``self.workers`` forked processes when there are enough of them.
        """
        return self._result([self._count_frames(positions, world_rotations, keep_flags)])

    def evaluate(self, motion: Motion, keep_flags: bool = False) -> PenResult:
        """Pen of ``motion`` on the character's skeleton, by chunks of ``FRAME_CHUNK`` frames (bounded memory on
        long clips, with a progress bar when there are several; the result is that of one pass)."""
        sk = self.character.skeleton
        motion.check_skeleton(sk)
        chunks = list(frame_chunks(motion.num_frames)) or [(0, 0)]
        bar = progress_bar(total=motion.num_frames, desc="Pen metric", unit="frame", leave=False) if len(chunks) > 1 else None
        blocks = []
        try:
            for a, b in chunks:
                pos, rot = motion_world(sk, motion.frames(a, b))
                blocks.append(self._count_frames(pos, rot, keep_flags))
                if bar is not None:
                    bar.update(b - a)
        finally:
            if bar is not None:
                bar.close()
        return self._result(blocks)

    def _count_frames(self, positions: np.ndarray, world_rotations: np.ndarray, keep_flags: bool) -> tuple:
        """``_count`` of posed frames, their spans shared by forked workers when there are enough frames."""
        T = positions.shape[0]
        # Spans of TASK_FRAMES handed out as workers get free: one slowed worker does not hold up the clip.
        spans = np.array_split(np.arange(T), max(self.workers, -(-T // TASK_FRAMES)) if T >= 8 * self.workers else 1)
        if len(spans) > 1 and self.workers > 1 and fork_available():
            global _FORKED_METRIC
            _FORKED_METRIC = self
            ctx = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(min(self.workers, len(spans)), mp_context=ctx) as pool:
                parts = list(pool.map(_count_span, [(positions[s], world_rotations[s], keep_flags) for s in spans]))
            _FORKED_METRIC = None
        else:
            parts = [self._count(positions, world_rotations, keep_flags)]
        return _joined(parts)

    def _result(self, blocks: list[tuple]) -> PenResult:
        """The ``PenResult`` of consecutive ``_count_frames`` blocks (counts, hits, lowest, strict hits)."""
        counts, hits, lowest, strict_hits = _joined(blocks)
        T = counts.shape[0]
        nq, nq_s, nq_l = self.num_query
        per = counts[:, 0] / max(nq, 1)
        per_s = counts[:, 1] / max(nq_s, 1)
        per_l = counts[:, 2] / max(nq_l, 1)
        rest = self.rest_floor()
        flags = flags_strict = None
        if hits is not None:
            flags = np.zeros((T, self.character.num_vertices), bool)
            flags[:, self.query_ids] = hits >= 0
            flags_strict = np.zeros_like(flags)
            flags_strict[:, self.query_ids] = strict_hits
        return PenResult(float(per.mean()), float(per_s.mean()), float(per_l.mean()), per, per_s, per_l,
                         rest[0], rest[1], rest[2], flags, flags_strict, lowest, hits)

    def _count(self, positions: np.ndarray, world_rotations: np.ndarray, keep_flags: bool):
        """Penetrating counts (T, 3) of posed frames, lowest vertex heights (T,), and if asked (T, N) hit
        references and strict hit flags."""
        T = positions.shape[0]
        counts = np.zeros((T, 3), np.int64)
        lowest = np.zeros(T)
        hits = np.full((T, self.query_ids.size), -1, np.int32) if keep_flags else None
        strict = np.zeros((T, self.query_ids.size), bool) if keep_flags else None
        chunk = 16  # skin a few frames at a time: bounded memory for long clips
        starts = self._starts()
        for a in range(0, T, chunk):
            # The sign tests need the normals' directions only: not renormalised.
            verts, normals = self.skinner.vertices_and_normals(positions[a:a + chunk], world_rotations[a:a + chunk],
                                                               unit=False)
            lowest[a:a + verts.shape[0]] = verts[..., 1].min(axis=1)
            posed = np.ascontiguousarray(verts.transpose(1, 0, 2))  # vertex-major, as the skinner makes them
            for k in range(verts.shape[0]):
                counts[a + k] = self._frame(posed, k, normals[k], starts, None if hits is None else hits[a + k],
                                            None if strict is None else strict[a + k])
        return counts, hits, lowest, strict

    def rest_floor(self) -> tuple[float, float, float]:
        """(Pen, strict Pen, limb Pen) of the character's rest pose."""
        if self._rest_result is None:
            rest = np.ascontiguousarray(self.character.vertices[:, None], dtype=np.float64)
            counts = self._frame(rest, 0, self.rest_normals, self._starts(), None)
            self._rest_result = tuple(c / max(n, 1) for c, n in zip(counts, self.num_query))
        return self._rest_result


_FORKED_METRIC: "PenetrationMetric | None" = None


def _joined(parts: list[tuple]) -> tuple:
    """Consecutive ``_count`` outputs (counts, hits, lowest, strict hits) joined along frames (None stays None)."""
    return tuple(None if parts[0][k] is None else np.concatenate([p[k] for p in parts]) for k in range(4))


def _count_span(args):
    """Worker side of ``evaluate_world``: the metric comes with the fork."""
    return _FORKED_METRIC._count(*args)


def penetration_naive(metric: PenetrationMetric, positions: np.ndarray,
                      world_rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brute-force per-frame (Pen, strict Pen, limb Pen), (T,) each, with the definition of ``PenetrationMetric``.

    For small meshes only: O(T x V^2) distances.
    """
    ch = metric.character
    verts, normals = skin_with_normals(ch, positions, world_rotations, metric.rest_normals)
    nq, nq_s, nq_l = metric.num_query
    T = positions.shape[0]
    per, per_s, per_l = np.zeros(T), np.zeros(T), np.zeros(T)
    for t in range(T):
        v, n = verts[t], normals[t]
        for group, sets in metric.groups.items():
            ref = np.concatenate([metric.part_index[k] for k in sets.parts])
            keep = metric.regions.parts[ref] != sets.junction
            for qi, q_id in enumerate(sets.query):
                d = np.linalg.norm(v[ref] - v[q_id], axis=1)
                r = ref[np.argmin(d)]
                hit = np.dot(v[r] - v[q_id], n[r]) > 0
                per[t] += hit
                per_l[t] += hit and group in LIMB_GROUPS
                if sets.strict_query[qi] and keep.any():
                    rs = ref[keep][np.argmin(d[keep])]
                    per_s[t] += (np.dot(v[rs] - v[q_id], n[rs]) > 0) and not sets.border[rs]
    return per / max(nq, 1), per_s / max(nq_s, 1), per_l / max(nq_l, 1)
