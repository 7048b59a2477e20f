"""Exact nearest-neighbour trees for the Pen metric: pykdtree, with its OpenMP team pinned to one thread.

On the metric's frames (the torso's 1,100 and the head's 4,146 points of a
13,380-vertex preset) pykdtree builds a tree 2.4-4.9x and answers the queries
1.6-2.0x faster than scipy's ``cKDTree``, with the same exact nearest
neighbours in float64. Its queries run on an OpenMP team, and a thread that
has started a team of several threads cannot fork safely: a forked child
that queries a tree hangs in libgomp, and the toolkit forks workers (the Pen
metric's own, E_pen's term worker, evaluation pools). So every query runs
with the OpenMP team it lands in set to one thread for the calling thread,
and the thread's setting is given back after (a viewer's server thread
computes Pen too). That team is often torch's: torch loads its ``libgomp``
into the global symbol scope, and pykdtree's OpenMP calls then bind to it,
not to pykdtree's own copy; a process whose torch had run a parallel region
hung its forked Pen workers until this was handled. The metric's forked
workers do the sharing.
"""

from __future__ import annotations

import ctypes
import os
import threading
from contextlib import contextmanager

import numpy as np
from pykdtree.kdtree import KDTree
from threadpoolctl import ThreadpoolController

LEAF_SIZE = 16  # points per leaf: the fastest build plus query on 10^4-point frames (8 to 32 within 15%)


# Symbols looked up here as the dynamic linker binds pykdtree's OpenMP calls (POSIX only: Windows has no
# global scope, and ctypes.CDLL(None) fails there).
_GLOBAL_SCOPE = ctypes.CDLL(None) if os.name == "posix" else None


def _own_openmp_libraries() -> list:
    """pykdtree's own OpenMP libraries, found by their paths (none where the build has no OpenMP of its own)."""
    paths = [lib["filepath"] for lib in ThreadpoolController().info()
             if lib["user_api"] == "openmp" and "pykdtree" in lib["filepath"]]
    return [ctypes.CDLL(path) for path in paths]


_OWN_OPENMP = _own_openmp_libraries()


def _openmp_in_use() -> list:
    """The OpenMP libraries pykdtree's calls can land in: one loaded into the global scope first (torch loads its
    ``libgomp`` with ``RTLD_GLOBAL``, and pykdtree's ``GOMP_*`` calls then bind to it, not to pykdtree's own
    copy), looked up at each call since it may be loaded after this module, and pykdtree's own."""
    try:
        found = [] if _GLOBAL_SCOPE is None else [(_GLOBAL_SCOPE["omp_get_max_threads"],
                                                   _GLOBAL_SCOPE["omp_set_num_threads"])]
    except AttributeError:  # no OpenMP in the global scope
        found = []
    return found + [(lib.omp_get_max_threads, lib.omp_set_num_threads) for lib in _OWN_OPENMP]


_PINNED = threading.local()  # .on: this thread is inside ``one_thread``


@contextmanager
def one_thread():
    """Run pykdtree's OpenMP team on one thread for the calling thread, and give the thread its setting back
    after (OpenMP keeps the setting per thread, and torch's own team may be the one pykdtree uses). Trees and
    queries pin by themselves; a caller with many of them pins once around all (nested calls do nothing)."""
    if getattr(_PINNED, "on", False):
        yield
        return
    libraries = _openmp_in_use()
    before = [get() for get, _ in libraries]
    for _, set_num_threads in libraries:
        set_num_threads(1)
    _PINNED.on = True
    try:
        yield
    finally:
        _PINNED.on = False
        for (_, set_num_threads), n in zip(libraries, before):
            set_num_threads(n)


class PointTree:
    """A kd-tree over points (M, 3) for several ``query`` calls."""

    def __init__(self, points: np.ndarray):
        self.size = points.shape[0]
        if self.size:
            with one_thread():
                self._tree = KDTree(np.ascontiguousarray(points, dtype=np.float64), leafsize=LEAF_SIZE)

    def query(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances (N,) and indices (N,) into the points of the nearest point of each query (N, 3), float64,
        exact (the first found of exact ties); ``(inf, -1)`` everywhere when there are no points."""
        if self.size == 0:
            return np.full(queries.shape[0], np.inf), np.full(queries.shape[0], -1, np.int64)
        with one_thread():
            distance, index = self._tree.query(np.ascontiguousarray(queries, dtype=np.float64), k=1)
        return distance, index.astype(np.int64)


def nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``PointTree(points).query(queries)``: the nearest of ``points`` (M, 3) to each query (N, 3)."""
    return PointTree(points).query(queries)
