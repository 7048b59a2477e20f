"""E_pen served by a forked child process: the same numbers as in-process, errors reach the caller."""

import numpy as np
import pytest

from refm_opt.energy.term_worker import TermWorker, fork_available
from refm_opt.skeleton import Motion
from refm_opt.energy.config import EnergyConfig
from refm_opt.energy.problem import EnergyProblem
from refm_opt.solver import solve
from capsules import arm_poses

pytestmark = pytest.mark.skipif(not fork_available(), reason="this platform cannot fork child processes")


def test_worker_gives_the_terms_own_value_and_gradient(capsules):
    ch, m, term = capsules
    rot, root = arm_poses(ch.skeleton, m, [0.0, 0.2, -0.2])
    worker = TermWorker(term)
    try:
        for need_gradient in (True, False):
            value, grad, pairs = worker.value_and_gradient(rot, root, need_gradient)
            ref_value, ref_grad, ref_pairs = term.value_and_gradient(rot, root, need_gradient)
            assert value == ref_value and value > 0
            assert np.array_equal(pairs, ref_pairs)
            assert (grad is None) == (ref_grad is None)
            if grad is not None:
                assert np.array_equal(grad, ref_grad)
        assert worker.seconds > 0 and worker.height == term.height
    finally:
        worker.close()
    assert not worker.running


def test_solve_with_worker_equals_solve_in_process(capsules):
    ch, m, term = capsules
    sk = ch.skeleton
    T = 5
    motion = Motion(np.broadcast_to(sk.rest_rotations, (T, sk.num_joints, 4)), np.tile(sk.offsets[0], (T, 1)), 60.0)
    worker = TermWorker(term)
    try:
        results = [solve(EnergyProblem(sk, m, motion, EnergyConfig(curv=0.0, pen=20.0), pen_term=t, units="raw"))
                   for t in (term, worker)]
    finally:
        worker.close()
    assert results[0].steps_accepted >= 1
    assert results[0].energy_history == results[1].energy_history
    assert np.array_equal(results[0].motion.rotations, results[1].motion.rotations)


class _Failing:
    height = 1.0

    def value_and_gradient(self, rotations, root, need_gradient=True):
        raise ValueError("frame 3 has no mesh")


def test_an_error_in_the_child_reaches_the_caller_and_the_worker_goes_on():
    worker = TermWorker(_Failing())
    try:
        for _ in range(2):
            with pytest.raises(RuntimeError, match="ValueError: frame 3 has no mesh"):
                worker.value_and_gradient(np.zeros((1, 1, 4)), np.zeros((1, 3)))
    finally:
        worker.close()


def test_a_closed_worker_restarts_on_the_next_request(capsules):
    ch, m, term = capsules
    rot, root = arm_poses(ch.skeleton, m, [0.2])
    worker = TermWorker(term)
    try:
        first = worker.value_and_gradient(rot, root)[0]
        worker.close()
        assert not worker.running
        assert worker.value_and_gradient(rot, root)[0] == first and worker.running
    finally:
        worker.close()


def test_few_worker_processes_stay_running():
    from refm_opt.energy.pen_terms import WORKERS_RUNNING, keep_running

    workers = [TermWorker(_Failing()) for _ in range(WORKERS_RUNNING + 2)]
    try:
        for w in workers:
            w._start()
            keep_running(w)
        assert [w.running for w in workers] == [False, False] + [True] * WORKERS_RUNNING
    finally:
        for w in workers:
            w.close()
