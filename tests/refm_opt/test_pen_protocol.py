"""E_pen terms behind one interface: submit/result in process equals value_and_gradient; PenConfig checks."""

import numpy as np
import pytest

from refm_opt.energy.config import PenConfig
from refm_opt.energy.pen_terms import pen_term_for
from refm_opt.energy.term_worker import TermWorker
from refm_opt.errors import InputError


def _rest_frames(skeleton, T):
    return np.broadcast_to(skeleton.rest_rotations, (T, skeleton.num_joints, 4)).copy(), np.tile(skeleton.offsets[0], (T, 1))


def test_inline_submit_and_result_equal_value_and_gradient(capsules):
    ch, _, term = capsules
    rot, root = _rest_frames(ch.skeleton, 3)
    direct = term.value_and_gradient(rot, root)
    seconds = term.seconds
    term.submit(rot, root)
    with pytest.raises(RuntimeError, match="collect the previous result"):
        term.submit(rot, root)
    value, grad, pairs = term.result()
    assert value == direct[0] and np.array_equal(grad, direct[1]) and np.array_equal(pairs, direct[2])
    assert term.seconds > seconds
    with pytest.raises(RuntimeError, match="nothing submitted"):
        term.result()
    term.submit(rot, root, need_gradient=False)
    assert term.result()[1] is None


def test_pen_term_for_builds_once_and_serves_by_a_worker_only_when_asked(capsules):
    ch, m, _ = capsules
    inline = pen_term_for(ch, m, PenConfig(samples=(40, 400), worker=False))
    assert pen_term_for(ch, m, PenConfig(samples=(40, 400), worker=False)) is inline
    assert not isinstance(inline, TermWorker)
    served = pen_term_for(ch, m, PenConfig(samples=(40, 400)))
    assert served is inline or (isinstance(served, TermWorker) and served.term is inline)
    assert pen_term_for(ch, m, PenConfig(formulation="spheres", worker=False)) is not inline


def test_pen_config_rejects_bad_settings_and_gives_the_stride():
    with pytest.raises(InputError, match="unknown E_pen formulation"):
        PenConfig(formulation="capsules")
    with pytest.raises(InputError, match="rate"):
        PenConfig(rate=0.0)
    assert PenConfig().stride(60.0) == 6 and PenConfig().stride(5.0) == 1
