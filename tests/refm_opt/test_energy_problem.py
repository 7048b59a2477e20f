"""The energy problem: one place scales the weights of an EnergyConfig (natural or raw units)."""

import numpy as np
import pytest

from refm_opt.energy.config import EnergyConfig
from refm_opt.energy.problem import PEN_DEPTH_UNIT, EnergyProblem
from refm_opt.pipeline import RetargetOptions, retarget


@pytest.fixture(scope="module")
def window(demo_clip, demo_target):
    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:20"))
    return result.pair.target, result.motion


def test_natural_units_scale_curvature_by_the_initial_motion_and_pen_by_a_centimetre(window, capsules):
    rig, motion = window
    _, _, term = capsules
    config = EnergyConfig(init=0.2, smo=0.3, curv=0.4, pen=1.5)
    natural = EnergyProblem(rig.skeleton, rig.mapping, motion, config, pen_term=term)
    raw = EnergyProblem(rig.skeleton, rig.mapping, motion, config, pen_term=term, units="raw")
    assert natural.kappa0 > 0 and raw.kappa0 == natural.kappa0
    np.testing.assert_array_equal(raw.weights, [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(natural.weights, [0.2, 0.3, 0.4 / natural.kappa0])
    assert raw.pen_weight == 1.5
    assert natural.pen_weight == pytest.approx(1.5 * term.height / (PEN_DEPTH_UNIT * 1.7))


def test_a_zero_weight_switches_its_term_off(window, capsules):
    rig, motion = window
    _, _, term = capsules
    off = EnergyProblem(rig.skeleton, rig.mapping, motion, EnergyConfig(pen=0.0, sem=0.0), pen_term=term,
                        semantic=object(), sem_target=np.zeros((4, 1)))
    assert off.pen_term is None and off.pen_weight == 0.0 and off.semantic is None and off.weights.size == 3
    assert "pen" not in off.evaluate(off.rot0, need_gradient=False)[1]
    with pytest.raises(ValueError, match="units"):
        EnergyProblem(rig.skeleton, rig.mapping, motion, units="metres")
