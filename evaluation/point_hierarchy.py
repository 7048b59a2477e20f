"""Exact nearest vertices for the Pen metric: a box hierarchy over a fixed vertex set, refitted every frame.

The Pen metric asks, for every query vertex of a group and every frame, for
its nearest vertex among the rest of the body and among that set less the
group's junction part (strict Pen). A kd-tree rebuilt per frame (pykdtree,
the previous method) pays the build, one search per set, and for a far query
point the descent from the root with no bound. Here:

- the hierarchy's topology is built once, on the rest pose (median splits
  along the longest axis, ``LEAF_SIZE`` points per leaf); every frame only
  refits its boxes to the posed vertices (one pass, leaves to root), so the
  result stays exact however the pose bends the boxes;
- one descent finds both nearest vertices: a node is entered while its box
  may hold a vertex as near as the best strict one (the best overall where
  the node holds junction vertices only);
- each query starts from its nearest vertices of the previous frame (their
  current distances are upper bounds), which prunes most of the descent in
  a smooth motion. The result does not depend on this start.

Ties: the lower vertex id wins (exact ties are the duplicated vertices of a
UV seam, which share position and normal). Box distances are computed so
that they never exceed a contained point's distance in floating point
(component differences are monotone), and a box as near as the bound is
entered, so the result is the lexicographic minimum of (squared distance,
vertex id) over the set. Compiled with numba (no threads: the metric forks
its own workers); the first call compiles, later processes load the cache.
"""

from __future__ import annotations

import numba
import numpy as np

LEAF_SIZE = 8  # points per leaf
_STACK = 64  # descent stack entries: a median-split hierarchy of up to 2^60 points is shallower


def _compiled(**options):
    """``numba.njit`` (no GIL) with its on-disk cache, or without one where numba finds no folder it can write
    (a read-only install without a writable home): compiled once per process then."""
    def wrap(function):
        try:
            return numba.njit(cache=True, nogil=True, **options)(function)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return numba.njit(nogil=True, **options)(function)
    return wrap


class PointHierarchy:
    """A box hierarchy over vertices ``ids`` (M,) of a mesh, topology from their rest positions.

    Parameters
    ----------
    rest : (V, 3) float, rest positions of every vertex of the mesh.
    ids : (M,) int, the vertices in the hierarchy (M may be 0).
    junction : (M,) bool, vertices left out of the strict search.
    """

    def __init__(self, rest: np.ndarray, ids: np.ndarray, junction: np.ndarray):
        ids = np.asarray(ids, np.int64)
        order, nodes = _median_split(np.ascontiguousarray(rest[ids], dtype=np.float64), LEAF_SIZE)
        self.ids = ids[order]  # (M,) vertex ids in leaf order
        self.junction = np.asarray(junction, bool)[order]  # (M,)
        self.nodes = nodes  # (K, 4) int64: left child, right child (-1 for a leaf), first point, end point
        strict_before = np.concatenate([[0], np.cumsum(~self.junction)])
        self.has_strict = strict_before[nodes[:, 3]] > strict_before[nodes[:, 2]]  # (K,) bool
        self.low = np.zeros((len(nodes), 3))  # (K, 3) box corners, refitted per frame
        self.high = np.zeros((len(nodes), 3))

    @property
    def size(self) -> int:
        return self.ids.size

    def nearest(self, posed: np.ndarray, frame: int, query: np.ndarray, start: np.ndarray,
                start_strict: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest vertex ids (N,) of query vertices ``query`` (N,) in frame ``frame`` of ``posed`` (V, T, 3)
        (vertex-major, as the skinner makes them): among all the hierarchy's vertices and among its strict
        ones (-1 where there is none). ``start`` and ``start_strict`` (N,) are hierarchy positions to start
        from (-1: none); they are overwritten with the answers' positions, the next frame's start."""
        near = np.full(query.size, -1, np.int64)
        near_strict = np.full(query.size, -1, np.int64)
        if self.size:
            _refit(posed, frame, self.ids, self.nodes, self.low, self.high)
            _nearest_two(posed, frame, query, self.ids, self.junction, self.nodes, self.has_strict, self.low,
                         self.high, start, start_strict)
            np.take(self.ids, start, out=near, mode="clip")
            np.take(self.ids, start_strict, out=near_strict, mode="clip")
            near[start < 0] = -1
            near_strict[start_strict < 0] = -1
        return near, near_strict


@_compiled()
def _median_split(points, leaf_size):
    """Point order (M,) and nodes (K, 4) of a hierarchy over ``points`` (M, 3), in depth-first order (children
    after their parent): each node splits its points at the median of its box's longest axis."""
    M = points.shape[0]
    order = np.arange(M)
    nodes = np.full((max(2 * M - 1, 0), 4), -1, np.int64)  # a binary tree over M leaves' worth of points
    pending = np.empty((_STACK, 4), np.int64)  # (first, end, parent, which child of it)
    top, count = 0, 0
    if M:
        pending[0] = (0, M, -1, 0)
        top = 1
    while top > 0:
        top -= 1
        a, b, parent, side = pending[top]
        k = count
        count += 1
        nodes[k, 2], nodes[k, 3] = a, b
        if parent >= 0:
            nodes[parent, side] = k
        if b - a > leaf_size:
            low = np.full(3, np.inf)
            high = np.full(3, -np.inf)
            for i in range(a, b):
                for d in range(3):
                    low[d] = min(low[d], points[order[i], d])
                    high[d] = max(high[d], points[order[i], d])
            axis = np.argmax(high - low)
            values = np.empty(b - a)
            for i in range(a, b):
                values[i - a] = points[order[i], axis]
            order[a:b] = order[a:b][np.argsort(values)]
            mid = a + (b - a) // 2
            pending[top] = (mid, b, k, 1)  # the right child waits; the left one is next (depth first)
            pending[top + 1] = (a, mid, k, 0)
            top += 2
    return order, nodes[:count]


@_compiled()
def _refit(posed, frame, ids, nodes, low, high):
    """Boxes of every node to the points' positions in ``frame`` (leaves, then parents: children come later)."""
    for k in range(nodes.shape[0] - 1, -1, -1):
        left, right = nodes[k, 0], nodes[k, 1]
        if left < 0:
            for d in range(3):
                low[k, d] = np.inf
                high[k, d] = -np.inf
            for p in range(nodes[k, 2], nodes[k, 3]):
                v = ids[p]
                for d in range(3):
                    x = posed[v, frame, d]
                    low[k, d] = min(low[k, d], x)
                    high[k, d] = max(high[k, d], x)
        else:
            for d in range(3):
                low[k, d] = min(low[left, d], low[right, d])
                high[k, d] = max(high[left, d], high[right, d])


@_compiled(inline="always")
def _box_distance(qx, qy, qz, low, high, k):
    """Squared distance from a point to node ``k``'s box (0 inside); never above a contained point's."""
    dx = max(low[k, 0] - qx, 0.0, qx - high[k, 0])
    dy = max(low[k, 1] - qy, 0.0, qy - high[k, 1])
    dz = max(low[k, 2] - qz, 0.0, qz - high[k, 2])
    return dx * dx + dy * dy + dz * dz


@_compiled(inline="always")
def _offered(posed, frame, qx, qy, qz, ids, junction, p, found):
    """``found`` (squared distance, vertex id, position overall, the same for the strict set) with the point at
    position ``p`` taken where it is nearer, or as near with a lower id."""
    u = ids[p]
    ex, ey, ez = posed[u, frame, 0] - qx, posed[u, frame, 1] - qy, posed[u, frame, 2] - qz
    d = ex * ex + ey * ey + ez * ez
    d_all, id_all, p_all, d_strict, id_strict, p_strict = found
    if d < d_all or (d == d_all and u < id_all):
        d_all, id_all, p_all = d, u, p
    if not junction[p] and (d < d_strict or (d == d_strict and u < id_strict)):
        d_strict, id_strict, p_strict = d, u, p
    return d_all, id_all, p_all, d_strict, id_strict, p_strict


@_compiled()
def _nearest_two(posed, frame, query, ids, junction, nodes, has_strict, low, high, best, best_strict):
    """For each query vertex, the positions of its nearest point overall and nearest strict point, written
    into ``best`` and ``best_strict`` (N,), which hold the positions to start from (-1: none)."""
    stack = np.empty(_STACK, np.int64)
    stack_distance = np.empty(_STACK)
    for n in range(query.shape[0]):
        v = query[n]
        qx, qy, qz = posed[v, frame, 0], posed[v, frame, 1], posed[v, frame, 2]
        found = (np.inf, -1, -1, np.inf, -1, -1)  # (squared distance, vertex id, position) overall, then strict
        for p in (best[n], best_strict[n]):  # the starts: exact distances, so upper bounds
            if p >= 0:
                found = _offered(posed, frame, qx, qy, qz, ids, junction, p, found)
        stack[0] = 0
        stack_distance[0] = _box_distance(qx, qy, qz, low, high, 0)
        top = 1
        while top > 0:
            top -= 1
            k = stack[top]
            if stack_distance[top] > (found[3] if has_strict[k] else found[0]):
                continue
            left, right = nodes[k, 0], nodes[k, 1]
            if left < 0:
                for p in range(nodes[k, 2], nodes[k, 3]):
                    found = _offered(posed, frame, qx, qy, qz, ids, junction, p, found)
                continue
            d_left = _box_distance(qx, qy, qz, low, high, left)
            d_right = _box_distance(qx, qy, qz, low, high, right)
            if d_left <= d_right:  # the nearer child on top, searched first
                stack[top], stack_distance[top] = right, d_right
                stack[top + 1], stack_distance[top + 1] = left, d_left
            else:
                stack[top], stack_distance[top] = left, d_left
                stack[top + 1], stack_distance[top + 1] = right, d_right
            top += 2
        best[n] = found[2]
        best_strict[n] = found[5]
