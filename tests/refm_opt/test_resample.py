"""Resampling and frame ranges."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.resample import parse_frame_range, resample, resample_window, resampled_length, slerp_frames
from refm_opt.skeleton import Motion


def _turning(T, fps, rate=1.0):
    """A joint turning about +Y at ``rate`` rad/s and a root moving 1 m/s along +X."""
    t = np.arange(T) / fps
    rot = np.stack([quat.identity((T,)), quat.from_axis_angle(np.array([0.0, 1, 0]), rate * t)], axis=1)
    return Motion(rot, np.stack([t, np.zeros(T), np.zeros(T)], axis=1), fps)


def test_lengths_keep_the_duration():
    assert resampled_length(61, 60.0, 30.0) == 31 and resampled_length(61, 60.0, 120.0) == 121
    assert resampled_length(1, 60.0, 30.0) == 1


def test_resample_follows_uniform_motion_exactly_and_keeps_the_same_rate():
    m = _turning(61, 60.0)
    up = resample(m, 120.0)
    assert up.num_frames == 121 and up.fps == 120.0
    t = np.arange(121) / 120.0
    np.testing.assert_allclose(up.root_translation[:, 0], t, atol=1e-12)
    expected = quat.from_axis_angle(np.array([0.0, 1, 0]), t)
    np.testing.assert_allclose(np.abs(np.sum(up.rotations[:, 1] * expected, axis=-1)), 1.0, atol=1e-12)
    assert resample(m, 60.0) is m
    with pytest.raises(ValueError):
        resample(m, 0.0)


def test_slerp_frames_hits_the_source_frames():
    q = _turning(11, 10.0).rotations
    np.testing.assert_allclose(slerp_frames(q, 10.0, 20.0, 21)[::2], q, atol=1e-12)


def test_frame_ranges():
    assert parse_frame_range("10:20", 100) == (10, 20) and parse_frame_range(":5", 100) == (0, 5)
    assert parse_frame_range("-10:", 100) == (90, 100)
    for bad in ("5", "a:b", "20:10"):
        with pytest.raises(ValueError):
            parse_frame_range(bad, 100)


@pytest.mark.parametrize("fps", [60.0, 30.0, 50.0, 144.0, 120.0])
def test_a_resampled_window_is_those_frames_of_the_whole_resample(fps, rng):
    """``resample_window`` (what the direct refinement makes per window of a long clip) equals slicing ``resample``."""
    T = 500
    motion = Motion(quat.normalize(rng.normal(size=(T, 5, 4))), rng.normal(size=(T, 3)), 120.0,
                    rng.normal(size=(T, 5, 3)))
    whole = resample(motion, fps)
    for a, b in ((0, 10), (37, 200), (whole.num_frames - 15, whole.num_frames), (-5, None)):
        part, want = resample_window(motion, fps, a, b), whole.frames(a, b)
        np.testing.assert_array_equal(part.rotations, want.rotations)
        np.testing.assert_array_equal(part.root_translation, want.root_translation)
        np.testing.assert_array_equal(part.joint_translations, want.joint_translations)
        assert part.fps == fps
