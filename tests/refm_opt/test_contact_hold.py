"""The contact hold: the refinement leaves each leg as initialised while the source's foot is down."""

import numpy as np
import pytest

from refm_opt.contact_hold import contact_weight, leg_freedom
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.refine_direct import DirectConfig, refine_direct


def test_contact_weight_is_one_on_contacts_and_fades_out():
    contact = np.zeros(30, bool)
    contact[10:15] = True
    w = contact_weight(contact, 4)
    assert np.all(w[10:15] == 1.0)
    assert np.all(w[:5] == 0.0) and np.all(w[20:] == 0.0)
    assert np.all(np.diff(w[5:11]) > 0) and np.all(np.diff(w[14:20]) < 0)
    assert np.all(contact_weight(np.zeros(5, bool), 3) == 0.0)


@pytest.fixture(scope="module")
def walk(demo_clip, demo_target):
    return retarget(demo_clip, demo_target, RetargetOptions(init="ik", frames="0:60"))


def test_legs_are_held_during_contacts_and_nothing_else_is(walk):
    pair = walk.pair
    free = leg_freedom(pair, pair.source.motion).window(0, pair.source.motion.num_frames)
    m = pair.target.mapping
    legs = [m.rig_index(f"{s}{j}") for s in ("Left", "Right") for j in ("UpLeg", "Leg", "Foot", "ToeBase")]
    others = np.setdiff1d(np.arange(free.shape[1]), legs)
    assert np.all(free[:, others] == 1.0)
    assert (free[:, legs] == 0.0).mean() > 0.2 and (free[:, legs] == 1.0).any()
    assert np.all(free[:, m.rig_index("LeftUpLeg")] == free[:, m.rig_index("LeftFoot")])


def test_refinement_keeps_held_legs_as_initialised(walk):
    from refm_opt.energy.problem import editable_joints

    pair = walk.pair
    out, report = refine_direct(pair, walk.motion, DirectConfig())  # E_sem moves the legs too
    assert report["energy"]["contact_hold"].startswith("on:")
    free = leg_freedom(pair, pair.source.motion).window(0, walk.motion.num_frames)
    held = free == 0.0
    assert held.any()
    np.testing.assert_allclose(np.abs(np.sum(out.rotations * walk.motion.rotations, axis=-1))[held], 1.0, rtol=0,
                               atol=1e-12)
    editable = list(editable_joints(pair.target.skeleton, pair.target.mapping))
    assert np.any(out.rotations[:, editable] != walk.motion.rotations[:, editable])  # the rest still moves
    loose, report = refine_direct(pair, walk.motion, DirectConfig(contact_hold=False))
    assert report["energy"]["contact_hold"] == "off"
    # Without the hold some of those leg frames turn (up to about 1.1 degrees on this walk, 96% of them).
    assert not np.allclose(np.abs(np.sum(loose.rotations * walk.motion.rotations, axis=-1))[held], 1.0, rtol=0,
                           atol=1e-12)


def test_compact_freedom_windows_and_resamples():
    from refm_opt.contact_hold import LegFreedom

    free = LegFreedom(np.array([[0.0, 1.0], [0.5, 1.0], [1.0, 0.0]]), ((1, 2), (4,)), 6)
    w = free.window(1, 3)
    np.testing.assert_array_equal(w, [[1, 0.5, 0.5, 1, 1, 1], [1, 1, 1, 1, 0, 1]])
    half = free.resampled(np.array([0.0, 0.25, 0.5, 1.0]), 2.0)  # frames at 0, 0.5, 1 s
    np.testing.assert_allclose(half.free[:, 0], [0.0, 0.25, 0.5, 1.0])
    assert free.held_share() == pytest.approx(3 / 6)
