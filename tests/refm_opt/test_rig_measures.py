"""Rig sizes: one NumPy leg length with its torch twin (tested equal), the chain height, the mesh height."""

import numpy as np
import pytest
import torch

from learned.features import leg_length, rest_body_positions
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.rig_measures import rest_leg_length, rig_height


def test_torch_leg_length_equals_the_numpy_one(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    rest = torch.as_tensor(rest_body_positions(sk, m), dtype=torch.float64)[None]
    assert float(leg_length(rest)[0]) == pytest.approx(rest_leg_length(sk, m), rel=1e-12)


def test_heights_of_the_demo_character_are_those_of_a_person(demo_target):
    sk, ch = demo_target.skeleton, demo_target.character
    assert 1.4 < rig_height(sk, map_rig(sk)) < 2.0 and 1.4 < ch.height < 2.0
    assert ch.height == pytest.approx(float(np.ptp(ch.vertices[:, 1])))
