"""Frame chunks: long-clip operations done by chunks give bit-identical results to whole-clip ones."""

import numpy as np
import pytest

from refm_opt import chunks
from refm_opt import quaternion as quat
from refm_opt.chunks import frame_chunks
from refm_opt.errors import InputError
from refm_opt.io.bvh import bvh_bytes, read_bvh
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.resample import slerp_frames
from refm_opt.skeleton import Motion


def test_frame_chunks_cover_the_frames_in_order():
    assert list(frame_chunks(5, 2)) == [(0, 2), (2, 4), (4, 5)]
    assert list(frame_chunks(0, 2)) == []
    assert list(frame_chunks(3)) == [(0, 3)]


def _whole_clip_sign_continuity(q):
    """The flip rule over all frames at once (the definition)."""
    q = np.array(q, dtype=float)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    q[1:] *= np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)[..., None]
    return q


@pytest.mark.parametrize("chunk", [1, 3, 7, 2048])
def test_sign_continuity_by_chunks_equals_the_whole_clip_rule(chunk, rng, monkeypatch):
    monkeypatch.setattr(chunks, "FRAME_CHUNK", chunk)
    q = rng.normal(size=(50, 3, 4))
    np.testing.assert_array_equal(quat.sign_continuity(q, axis=0), _whole_clip_sign_continuity(q))
    np.testing.assert_array_equal(quat.sign_continuity(q.transpose(1, 0, 2), axis=1),
                                  _whole_clip_sign_continuity(q).transpose(1, 0, 2))
    assert quat.sign_continuity(q[:1]).shape == (1, 3, 4)


def test_slerp_frames_by_chunks_is_bit_identical(rng, monkeypatch):
    q = quat.normalize(rng.normal(size=(40, 5, 4)))
    whole = slerp_frames(q, 30.0, 120.0, 157)
    monkeypatch.setattr(chunks, "FRAME_CHUNK", 7)
    np.testing.assert_array_equal(slerp_frames(q, 30.0, 120.0, 157), whole)


def test_copy_and_bvh_text_by_chunks_are_bit_identical(demo_clip, demo_target, monkeypatch):
    whole = retarget(demo_clip, demo_target, RetargetOptions())
    text = bvh_bytes(demo_target.skeleton, whole.motion)
    monkeypatch.setattr(chunks, "FRAME_CHUNK", 7)
    chunked = retarget(demo_clip, demo_target, RetargetOptions())
    np.testing.assert_array_equal(chunked.motion.rotations, whole.motion.rotations)
    np.testing.assert_array_equal(chunked.motion.root_translation, whole.motion.root_translation)
    assert bvh_bytes(demo_target.skeleton, chunked.motion) == text


def test_bvh_read_by_chunks_is_bit_identical(demo_paths, monkeypatch):
    whole = read_bvh(demo_paths[0])
    monkeypatch.setattr(chunks, "FRAME_CHUNK", 5)
    chunked = read_bvh(demo_paths[0])
    np.testing.assert_array_equal(chunked.motion.rotations, whole.motion.rotations)
    np.testing.assert_array_equal(chunked.motion.root_translation, whole.motion.root_translation)


def test_motion_checks_by_chunks_name_the_frame(monkeypatch):
    monkeypatch.setattr(chunks, "FRAME_CHUNK", 4)
    rot = np.zeros((10, 2, 4))
    rot[..., 0] = 1.0
    rot[6, 1] = 0.0
    with pytest.raises(InputError, match="frame 6"):
        Motion(rot, np.zeros((10, 3)), 30.0)
    rot[6, 1, 0] = 2.0  # not unit: renormalised there only, the given array unchanged
    m = Motion(rot, np.zeros((10, 3)), 30.0)
    assert m.rotations[6, 1, 0] == 1.0 and rot[6, 1, 0] == 2.0
    rot[8, 0, 2] = np.nan
    with pytest.raises(InputError, match="frame 8"):
        Motion(rot, np.zeros((10, 3)), 30.0)


@pytest.mark.parametrize("chunk", [1, 4, 2048])
def test_joint_positions_by_chunks_are_those_of_the_whole_clip(chunk, demo_clip, monkeypatch):
    from refm_opt.kinematics import joint_positions, motion_world

    sk, motion = demo_clip.skeleton, demo_clip.motion.frames(0, 11)
    whole = motion_world(sk, motion)[0]
    monkeypatch.setattr(chunks, "FRAME_CHUNK", chunk)
    np.testing.assert_array_equal(joint_positions(sk, motion, [0, 5, 2]), whole[:, [0, 5, 2]])
