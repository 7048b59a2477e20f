"""Cuts: root steps faster than a body moves split a clip."""

import numpy as np

from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.cuts import CUT_SPEED, cut_steps, segments
from refm_opt.rig_measures import rest_leg_length


def test_a_jump_is_a_cut_and_a_sprint_is_not(demo_target):
    leg = rest_leg_length(demo_target.skeleton, map_rig(demo_target.skeleton))
    assert 0.6 < leg < 1.1  # metres, an adult's thigh + shin
    fps = 30.0
    t = np.arange(60) / fps
    sprint = np.stack([10.0 * t, np.full_like(t, 0.9), 0 * t], axis=1)  # 10 m/s
    assert not cut_steps(sprint, fps, leg).any()
    jumped = sprint.copy()
    jumped[20:, 2] += 3.0
    cuts = cut_steps(jumped, fps, leg)
    assert np.flatnonzero(cuts).tolist() == [19]
    assert segments(cuts) == [(0, 20), (20, 60)]
    assert segments(cut_steps(sprint, fps, leg)) == [(0, 60)]
    assert segments(cut_steps(sprint[:1], fps, leg)) == [(0, 1)]
    assert cut_steps(jumped, fps, leg, max_speed=1e9).sum() == 0 and CUT_SPEED > 10.0 / leg
