import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.facing import apply_yaw, canonicalise, decanonicalise, facing_yaw
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.reference_pose import choose_base_pose, direction_children, reference_pose
from refm_opt.skeleton import Motion


@pytest.fixture(scope="module")
def rig(demo_clip):
    sk, motion = demo_clip.skeleton, demo_clip.motion
    mapping = map_rig(sk)
    local, root, name = choose_base_pose(sk, mapping, motion)
    ref = reference_pose(sk, mapping, direction_children(mapping), local, root, name)
    return sk, motion, mapping, ref.forward_local


def test_round_trip_exact(rig):
    sk, motion, mapping, fwd = rig
    canon, yaw = canonicalise(sk, motion, mapping, fwd)
    back = decanonicalise(canon, yaw)
    np.testing.assert_allclose(back.rotations * np.sign(back.rotations[..., :1] * motion.rotations[..., :1]),
                               motion.rotations, atol=1e-9)
    np.testing.assert_allclose(back.root_translation, motion.root_translation, atol=1e-9)
    assert facing_yaw(sk, canon, mapping, fwd) == pytest.approx(0.0, abs=1e-9)


def test_only_root_changes(rig):
    sk, motion, mapping, fwd = rig
    canon, _ = canonicalise(sk, motion, mapping, fwd)
    np.testing.assert_array_equal(canon.rotations[:, 1:], motion.rotations[:, 1:])
    np.testing.assert_allclose(canon.root_translation[:, 1], motion.root_translation[:, 1], atol=1e-12)


def test_equivariant_to_any_yaw(rig, rng):
    sk, motion, mapping, fwd = rig
    base, _ = canonicalise(sk, motion, mapping, fwd)
    for a in rng.uniform(-np.pi, np.pi, size=8):
        turned, _ = canonicalise(sk, apply_yaw(motion, a), mapping, fwd)
        dots = np.abs(np.sum(turned.rotations * base.rotations, axis=-1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)
        np.testing.assert_allclose(turned.root_translation, base.root_translation, atol=1e-9)


def test_fallback_when_hips_forward_is_vertical(rig):
    sk, motion, mapping, fwd = rig
    # Pitch the whole body 90 degrees forward (lying face down) after turning it by 0.7 rad.
    pitch = quat.from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)
    yaw = quat.yaw_quaternion(0.7)
    rot = motion.rotations.copy()
    rot[:, 0] = quat.multiply(quat.multiply(yaw, pitch), rot[:, 0])
    lying = Motion(rot, motion.root_translation, motion.fps)
    g = facing_yaw(sk, lying, mapping, fwd)
    assert np.isfinite(g)
    turned = apply_yaw(lying, 0.5)
    assert facing_yaw(sk, turned, mapping, fwd) == pytest.approx(g + 0.5, abs=1e-9)
