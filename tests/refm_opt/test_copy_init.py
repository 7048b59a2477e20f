"""Copy initialisation on its own: identity on the source's own rig; the root placement rules."""

import numpy as np
import pytest

from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.retarget.copy_init import copy_retarget, copy_rotations
from refm_opt.retarget.root_placement import CONTACT_PERCENTILE, foot_clearance, target_clearance
from refm_opt.rig import Rig, prepare_pair


@pytest.fixture(scope="module")
def self_pair(demo_clip):
    rig = Rig(demo_clip.skeleton, map_rig(demo_clip.skeleton), None, demo_clip.motion.frames(0, 30))
    return prepare_pair(rig, rig)


def test_copy_onto_the_same_rig_keeps_every_rotation_and_the_root(self_pair):
    motion = self_pair.source.motion
    out = copy_retarget(self_pair)
    dots = np.abs(np.sum(out.rotations * motion.rotations, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)  # the same rotations up to sign
    np.testing.assert_allclose(out.root_translation, motion.root_translation, atol=1e-9)
    np.testing.assert_array_equal(copy_rotations(self_pair, motion), out.rotations)


def test_foot_clearance_is_the_contact_percentile_and_without_a_mesh_scales_with_the_hips(self_pair):
    lowest = np.linspace(0.0, 1.0, 101)
    assert foot_clearance(lowest) == pytest.approx(CONTACT_PERCENTILE / 100.0)
    assert target_clearance(self_pair, [0], 0.04, 1.5) == pytest.approx(0.06)  # no mesh: ratio x the source's
