"""Exact nearest-neighbour trees for the Pen metric: pykdtree, with its OpenMP team pinned to one thread.

On the metric's frames (the torso's 1,100 and the head's 4,146 points of a
13,380-vertex preset) pykdtree builds a tree 2.4-4.9x and answers the queries
1.6-2.0x faster than scipy's ``cKDTree``, with the same exact nearest
neighbours in float64. Its queries run on an OpenMP team, and a thread that
has started a team of several threads cannot fork safely: a forked child
that queries a tree hangs in libgomp, and the toolkit forks workers (the Pen
metric's own, E_pen's term worker, evaluation pools). So before every query
the team of pykdtree's own OpenMP library (not torch's) is set to one thread
for the calling thread (a viewer's server thread computes Pen too); the
metric's forked workers do the sharing.
"""

from __future__ import annotations

import ctypes

import numpy as np
from pykdtree.kdtree import KDTree
from threadpoolctl import ThreadpoolController

LEAF_SIZE = 16  # points per leaf: the fastest build plus query on 10^4-point frames (8 to 32 within 15%)


def _own_openmp_setters() -> list:
    """``omp_set_num_threads`` of pykdtree's own OpenMP libraries, found by their paths (none where the build
    has no OpenMP of its own)."""
    paths = [lib["filepath"] for lib in ThreadpoolController().info()
             if lib["user_api"] == "openmp" and "pykdtree" in lib["filepath"]]
    return [ctypes.CDLL(path).omp_set_num_threads for path in paths]


_SET_NUM_THREADS = _own_openmp_setters()


def _one_thread() -> None:
    """Pin pykdtree's OpenMP team to one thread for the calling thread (OpenMP keeps the setting per thread,
    so every thread that queries sets it; a microsecond)."""
    for set_num_threads in _SET_NUM_THREADS:
        set_num_threads(1)


def nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (N,) and indices (N,) into ``points`` (M, 3) of the nearest point of each query (N, 3),
    float64, exact (the first found of exact ties); ``(inf, -1)`` everywhere when ``points`` is empty."""
    if points.shape[0] == 0:
        return np.full(queries.shape[0], np.inf), np.full(queries.shape[0], -1, np.int64)
    _one_thread()
    tree = KDTree(np.ascontiguousarray(points, dtype=np.float64), leafsize=LEAF_SIZE)
    distance, index = tree.query(np.ascontiguousarray(queries, dtype=np.float64), k=1)
    return distance, index.astype(np.int64)
