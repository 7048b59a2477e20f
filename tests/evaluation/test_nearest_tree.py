"""The Pen metric's kd-trees: exact nearest neighbours, and a process that used them can still fork workers."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from evaluation.nearest_tree import nearest


@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_matches_float64_brute_force_far_from_the_origin(offset):
    rng = np.random.default_rng(7)
    points = rng.normal(size=(3000, 3)) * 0.4 + offset
    queries = rng.normal(size=(500, 3)) * 0.4 + offset
    distance, index = nearest(points, queries)
    d = np.linalg.norm(queries[:, None] - points[None], axis=2)
    np.testing.assert_array_equal(index, np.argmin(d, axis=1))
    np.testing.assert_allclose(distance, d.min(axis=1), rtol=1e-12)


def test_an_empty_reference_set_gives_no_neighbour():
    distance, index = nearest(np.zeros((0, 3)), np.ones((4, 3)))
    assert np.all(np.isinf(distance)) and np.all(index == -1)


@pytest.mark.parametrize("torch_first", [False, True])
def test_a_process_that_queried_trees_still_forks_workers_that_query(torch_first):
    """Queries run on a one-thread OpenMP team: with several, a forked child that queries hangs. With torch
    imported first, pykdtree's OpenMP calls land in torch's libgomp (loaded into the global scope), whose team
    torch has used; its thread setting is given back after each query."""
    script = textwrap.dedent("""
        import multiprocessing, sys, numpy as np
        from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
        if sys.argv[1] == "torch":
            import torch
            torch.set_num_threads(2)
            float((torch.randn(4_000_000) * 2 + 1).sum())  # a parallel region on torch's OpenMP team
        from evaluation.nearest_tree import nearest

        def child(seed):
            rng = np.random.default_rng(seed)
            return float(nearest(rng.random((20000, 3)), rng.random((20000, 3)))[0].sum())

        def query_then_fork():
            child(0)  # this thread queries first, then forks workers that query
            with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
                assert list(pool.map(child, [1, 2])) == [child(1), child(2)]

        if __name__ == "__main__":
            query_then_fork()
            if sys.argv[1] == "torch":
                assert torch.get_num_threads() == 2, torch.get_num_threads()
            with ThreadPoolExecutor(1) as server:  # another thread, as the viewer's server
                server.submit(query_then_fork).result()
            print("ok")
    """)
    if not sys.platform.startswith("linux"):
        pytest.skip("fork is only used on Linux")
    done = subprocess.run([sys.executable, "-c", script, "torch" if torch_first else "plain"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_one_thread_nests_and_gives_the_setting_back():
    """A caller pins once around many trees and queries (each of which pins too): inside, the team is on one
    thread, the inner exit leaves it so, and the outer exit gives the setting back."""
    from evaluation.nearest_tree import _openmp_in_use, one_thread

    libraries = _openmp_in_use()
    if not libraries:
        pytest.skip("this pykdtree build has no OpenMP")
    before = [get() for get, _ in libraries]
    for _, set_num_threads in libraries:
        set_num_threads(3)
    try:
        with one_thread():
            with one_thread():
                nearest(np.eye(3), np.ones((2, 3)))
            assert [get() for get, _ in libraries] == [1] * len(libraries)  # the inner exit kept the pin
        assert [get() for get, _ in libraries] == [3] * len(libraries)
    finally:
        for (_, set_num_threads), n in zip(libraries, before):
            set_num_threads(n)
