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


@pytest.fixture(scope="module")
def standing_source(demo_clip, demo_target):
    """A source on a rig whose rest is a standing T-pose (the demo character's), 30 frames of walking."""
    from refm_opt.pipeline import RetargetOptions, retarget

    walk = retarget(demo_clip, demo_target, RetargetOptions(frames="0:30")).motion
    sk = demo_target.skeleton
    return Rig(sk, map_rig(sk), None, walk)


@pytest.mark.parametrize("scale", [1.0, 1.3])
def test_identical_rests_give_bit_identical_copies_for_every_alignment(standing_source, scale):
    """Identical rests: every alignment copies the same bits. Same rest rotations with every bone 1.3x longer:
    the same rotation bits, and roots equal to rounding (the hip-height ratio is a quotient of other heights)."""
    from dataclasses import replace

    from refm_opt.reference_pose import ALIGNMENTS

    src_sk = standing_source.skeleton
    tgt_sk = replace(src_sk, offsets=src_sk.offsets * scale)
    target = Rig(tgt_sk, map_rig(tgt_sk))
    pairs = [prepare_pair(standing_source, target, align=a) for a in ALIGNMENTS]
    assert [p.target_ref.align for p in pairs] == list(ALIGNMENTS)  # each alignment was made, none fell back
    outs = [copy_retarget(p) for p in pairs]
    for out in outs[1:]:
        np.testing.assert_array_equal(out.rotations, outs[0].rotations)
        if scale == 1.0:
            np.testing.assert_array_equal(out.root_translation, outs[0].root_translation)
        else:
            np.testing.assert_allclose(out.root_translation, outs[0].root_translation, rtol=0, atol=1e-12)


def test_alignments_differ_where_the_rests_differ(standing_source):
    """Target arms lowered 20 degrees at rest: ``swing`` and ``matched`` point the arms where the source's point,
    ``rest`` keeps the 20 degrees."""
    from dataclasses import replace

    from refm_opt import quaternion as quat
    from refm_opt.kinematics import motion_world

    src_sk = standing_source.skeleton
    m = standing_source.mapping
    rest = src_sk.rest_rotations.copy()
    arm = m.rig_index("LeftArm")
    _, rest_world = src_sk.rest_world
    axis = quat.rotate(quat.conjugate(rest_world[arm]), np.array([0.0, 0.0, 1.0]))  # forward, in the arm's frame
    rest[arm] = quat.multiply(rest[arm], quat.from_axis_angle(axis, np.deg2rad(-20.0)))
    lowered = replace(src_sk, rest_rotations=rest)
    target = Rig(lowered, map_rig(lowered))

    def arm_direction(sk, motion):
        pos, _ = motion_world(sk, motion)
        d = pos[:, m.rig_index("LeftForeArm")] - pos[:, arm]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    want = arm_direction(src_sk, standing_source.motion)
    angle = lambda a, b: np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))  # noqa: E731
    for align, error in (("swing", 0.0), ("matched", 0.0), ("rest", 20.0)):  # matched: 20 > its 15 degrees
        out = copy_retarget(prepare_pair(standing_source, target, align=align))
        np.testing.assert_allclose(angle(arm_direction(lowered, out), want), error, atol=0.01)
