"""The Pen metric's point hierarchy: exact nearest vertices (overall and strict) whatever the pose and the
search's start, and a process that used it can still fork workers that use it."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from evaluation.point_hierarchy import PointHierarchy


def lexicographic_nearest(posed, frame, query, ids):
    """Brute force: per query vertex, the id of lowest (squared distance, id) among ``ids`` (-1 if none)."""
    if ids.size == 0:
        return np.full(query.size, -1)
    d = ((posed[query, frame][:, None] - posed[ids, frame][None]) ** 2).sum(axis=2)
    return np.array([ids[np.lexsort((ids, row))[0]] for row in d])


@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_both_nearest_vertices_are_the_brute_force_ones_in_every_frame_whatever_the_start(offset):
    """Poses far from the rest (the boxes are refitted, not rebuilt), exact ties (duplicated vertices: the
    lower id wins), and starts that are none, the previous frame's answers or random positions."""
    rng = np.random.default_rng(3)
    V, T = 2500, 4
    rest = rng.normal(size=(V, 3)) + offset
    # Frames: the rest bent (a shear that grows with height) plus noise, so that the rest pose's boxes are wrong.
    posed = np.stack([rest + t * 0.6 * rest[:, 1:2] * [1.0, 0.0, 0.0] + 0.05 * rng.normal(size=(V, 3))
                      for t in range(T)], axis=1)
    posed[200:206] = posed[300]  # exact ties between reference vertices
    posed[0] = posed[300] + 1e-3  # a query point whose nearest vertices tie
    ids = np.arange(100, V)
    junction = rng.random(ids.size) < 0.3
    hierarchy = PointHierarchy(rest, ids, junction)
    query = np.arange(100)
    carried = (np.full(query.size, -1), np.full(query.size, -1))
    for t in range(T):
        want = lexicographic_nearest(posed, t, query, ids)
        want_strict = lexicographic_nearest(posed, t, query, ids[~junction])
        for starts in (carried, (np.full(query.size, -1), np.full(query.size, -1)),
                       (rng.integers(0, ids.size, query.size), rng.integers(-1, ids.size, query.size))):
            near, near_strict = hierarchy.nearest(posed, t, query, *starts)
            np.testing.assert_array_equal(near, want)
            np.testing.assert_array_equal(near_strict, want_strict)
    # The scene holds the tie: point 0 is equally near 200-205 and 300, and the lowest id wins in both sets.
    tied = (*range(200, 206), 300)
    assert near[0] == 200 and near_strict[0] == min(i for i in tied if not junction[i - 100])


def test_a_set_of_junction_vertices_only_or_no_vertices_has_no_strict_nearest():
    rng = np.random.default_rng(1)
    posed = rng.normal(size=(40, 1, 3))
    query = np.arange(5)
    only_junction = PointHierarchy(posed[:, 0], np.arange(5, 40), np.ones(35, bool))
    near, near_strict = only_junction.nearest(posed, 0, query, np.full(5, -1), np.full(5, -1))
    np.testing.assert_array_equal(near, lexicographic_nearest(posed, 0, query, np.arange(5, 40)))
    assert np.all(near_strict == -1)
    empty = PointHierarchy(posed[:, 0], np.zeros(0, np.int64), np.zeros(0, bool))
    near, near_strict = empty.nearest(posed, 0, query, np.full(5, -1), np.full(5, -1))
    assert np.all(near == -1) and np.all(near_strict == -1)


@pytest.mark.parametrize("torch_first", [False, True])
def test_a_process_that_searched_still_forks_workers_that_search(torch_first):
    """The Pen metric forks its workers after searching in the parent (its rest floor), and a batch worker
    has run torch's parallel regions by then: the children must not hang."""
    script = textwrap.dedent("""
        import multiprocessing, sys, numpy as np
        from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
        if sys.argv[1] == "torch":
            import torch
            torch.set_num_threads(2)
            float((torch.randn(4_000_000) * 2 + 1).sum())  # a parallel region on torch's OpenMP team
        from evaluation.point_hierarchy import PointHierarchy

        def child(seed):
            rng = np.random.default_rng(seed)
            posed = rng.random((20000, 1, 3))
            h = PointHierarchy(posed[:, 0], np.arange(10000, 20000), np.zeros(10000, bool))
            q = np.arange(10000)
            return int(h.nearest(posed, 0, q, np.full(q.size, -1), np.full(q.size, -1))[0].sum())

        def search_then_fork():
            child(0)  # this thread searches first, then forks workers that search
            with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
                assert list(pool.map(child, [1, 2])) == [child(1), child(2)]

        if __name__ == "__main__":
            search_then_fork()
            with ThreadPoolExecutor(1) as server:  # another thread, as the viewer's server
                server.submit(search_then_fork).result()
            print("ok")
    """)
    if not sys.platform.startswith("linux"):
        pytest.skip("fork is only used on Linux")
    done = subprocess.run([sys.executable, "-c", script, "torch" if torch_first else "plain"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_where_numba_can_write_no_cache_the_search_is_compiled_without_one():
    """A read-only install without a writable home: numba finds no cache folder (as for source with no file,
    used here) and the search compiles per process instead of failing at import."""
    import evaluation.point_hierarchy as module

    namespace = {"__name__": "point_hierarchy_without_a_file"}
    exec(compile(Path(module.__file__).read_text(), "<no file>", "exec"), namespace)
    rng = np.random.default_rng(2)
    posed = rng.normal(size=(60, 1, 3))
    hierarchy = namespace["PointHierarchy"](posed[:, 0], np.arange(10, 60), np.zeros(50, bool))
    near, _ = hierarchy.nearest(posed, 0, np.arange(10), np.full(10, -1), np.full(10, -1))
    np.testing.assert_array_equal(near, lexicographic_nearest(posed, 0, np.arange(10), np.arange(10, 60)))
