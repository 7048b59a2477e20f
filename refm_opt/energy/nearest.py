"""Exact nearest neighbours among small point sets, frame by frame (E_pen's correspondences).

E_pen looks up, for each of a few dozen query samples of a limb, the nearest
of a few thousand reference samples, on every sampled frame and for every
line-search candidate. A KD-tree per frame costs more to build than its few
queries save. Here all candidates are scored at once in float32 by one
batched product, ``|q - r|^2 - |q|^2 = |r|^2 - 2 q.r`` (``|q|^2`` does not
change the arg-min), in coordinates relative to the frame's first point. A
query whose runner-up (the lowest score once its best is set aside) lies
within ``REL_TOL`` of the frame's largest squared norm of its best (four
times the float32 rounding bound of a score difference, about 2.5e-6 of it)
is decided again in float64 from the exact squared distances of the
candidates in that band. The result is therefore the exact nearest neighbour
(the first of exact ties), whatever the float32 rounding.
"""

from __future__ import annotations

import numpy as np

REL_TOL = 1e-5  # ambiguity band, as a share of the frame's largest squared norm (about the first point)
CHUNK_ELEMENTS = 1 << 22  # float32 scores held at once (16 MB)


class FramePoints:
    """Points (F, S, 3) of F frames, any unit, among which ``nearest`` finds neighbours; prepared once
    (a float32 copy relative to each frame's first point, squared norms, the ambiguity band per frame) for any
    number of lookups."""

    def __init__(self, points: np.ndarray):
        self.points = points
        F, S = points.shape[:2]
        centred = (points - points[:, :1]).astype(np.float32)  # any point of the frame as its origin
        norm2 = np.einsum("fsd,fsd->fs", centred, centred)
        # score = [-2 q, 1] . [r, |r|^2]: one product per lookup gives |r|^2 - 2 q.r.
        self._query_rows = np.empty((F, S, 4), np.float32)
        self._query_rows[..., :3] = -2.0 * centred
        self._query_rows[..., 3] = 1.0
        self._reference_columns = np.empty((F, 4, S), np.float32)
        self._reference_columns[:, :3] = centred.transpose(0, 2, 1)
        self._reference_columns[:, 3] = norm2
        self._tol = (REL_TOL * norm2.max(axis=1)).astype(np.float32)  # (F,)

    def nearest(self, query_slots: np.ndarray, reference_slots: np.ndarray) -> np.ndarray:
        """(F, N) position in ``reference_slots`` (M,) of the nearest reference of each query (N,) per frame."""
        N, M = len(query_slots), len(reference_slots)
        q = self._query_rows[:, query_slots]
        r = self._reference_columns[:, :, reference_slots]
        out = np.empty((self.points.shape[0], N), np.int64)
        step = max(1, CHUNK_ELEMENTS // max(1, N * M))
        for a in range(0, out.shape[0], step):
            b = min(out.shape[0], a + step)
            score = np.matmul(q[a:b], r[a:b])  # (f, N, M): |r|^2 - 2 q.r
            best = np.argmin(score, axis=2)[..., None]
            band = np.take_along_axis(score, best, axis=2)[..., 0] + self._tol[a:b, None]
            out[a:b] = best[..., 0]
            np.put_along_axis(score, best, np.inf, axis=2)
            f, n = np.nonzero(np.min(score, axis=2) <= band)
            if f.size:
                np.put_along_axis(score, best, -np.inf, axis=2)  # the best is a candidate too
                out[a + f, n] = self._exact(score[f, n] <= band[f, n, None], a + f, query_slots[n], reference_slots)
        return out

    def _exact(self, candidates: np.ndarray, frames: np.ndarray, queries: np.ndarray,
               reference_slots: np.ndarray) -> np.ndarray:
        """For K ambiguous queries: the position in ``reference_slots`` of the nearest of each one's
        ``candidates`` (K, M) by float64 squared distance, the first on exact ties; ``frames``,
        ``queries``: (K,) frame and slot of each query."""
        k, m = np.nonzero(candidates)
        d = self.points[frames[k], reference_slots[m]] - self.points[frames[k], queries[k]]
        order = np.lexsort((m, np.einsum("kd,kd->k", d, d), k))  # by query, then distance, then position
        first = order[np.r_[True, k[order][1:] != k[order][:-1]]]  # one per query, in query order
        return m[first]
