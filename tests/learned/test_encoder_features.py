"""Encoder inputs: heading-, place- and proportion-free features, torch FK against NumPy FK, resampling and windows."""

import numpy as np
import pytest
import torch

from learned.encoder import EncoderConfig, SemanticEncoderNet, hop_distances
from learned.features import (
    BODY_JOINTS,
    BODY_PARENTS,
    body_positions,
    body_rig_joints,
    longer_leg,
    resample_frames,
    rest_body_positions,
    standard_body_features,
    torch_forward_positions,
    window_features,
    window_starts,
)


@pytest.fixture(scope="module")
def demo_positions(demo_clip):
    from refm_opt.mapping.rig_mapping import map_rig

    sk = demo_clip.skeleton
    mapping = map_rig(sk)
    m = demo_clip.motion.frames(0, 60)
    return (torch.tensor(body_positions(sk, mapping, m), dtype=torch.float64),
            torch.tensor(rest_body_positions(sk, mapping), dtype=torch.float64))


def _yaw(P, angle, shift):
    c, s = np.cos(angle), np.sin(angle)
    R = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=P.dtype)
    return P @ R.T + torch.tensor(shift, dtype=P.dtype)


def test_body_joints_are_a_closed_tree():
    assert len(BODY_JOINTS) == 22 and BODY_PARENTS[0] == -1
    assert all(0 <= p < j for j, p in enumerate(BODY_PARENTS) if j)
    d = hop_distances(BODY_PARENTS)
    assert d[BODY_JOINTS.index("LeftHand"), BODY_JOINTS.index("Hips")] == 7 and np.array_equal(d, d.T)


def test_features_ignore_heading_and_place(demo_positions):
    P, rest = demo_positions
    f0, c0 = window_features(P[None], rest[None], 60.0)
    f1, c1 = window_features(_yaw(P, 2.1, [3.0, 0.0, -1.5])[None], _yaw(rest, -0.7, [1.0, 0, 0])[None], 60.0)
    assert f0.shape == (1, 60, 22, 9) and c0.shape == (1, 22, 4)
    torch.testing.assert_close(f1, f0, atol=1e-9, rtol=0)
    torch.testing.assert_close(c1, c0, atol=1e-9, rtol=0)  # the rest pose is turned to its own heading
    _, c2 = window_features(P[None] * 2, rest[None] * 2, 60.0)  # and measured in leg lengths
    torch.testing.assert_close(c2, c0, atol=1e-9, rtol=0)


def test_standard_body_features_ignore_heading_and_place(demo_positions):
    P, rest = demo_positions
    f0 = standard_body_features(P[None], rest[None], 60.0)
    f1 = standard_body_features(_yaw(P, 2.1, [3.0, 0.0, -1.5])[None], _yaw(rest, -0.7, [1.0, 0, 0])[None], 60.0)
    assert f0.shape == (1, 60, 22, 9) and torch.isfinite(f0).all()
    torch.testing.assert_close(f1, f0, atol=1e-9, rtol=0)


def _motion_on(skeleton, motion, root_scale=1.0):
    from refm_opt.mapping.rig_mapping import map_rig
    from refm_opt.skeleton import Motion

    mapping = map_rig(skeleton)
    moved = Motion(motion.rotations, motion.root_translation * root_scale, motion.fps)
    return (torch.tensor(body_positions(skeleton, mapping, moved))[None],
            torch.tensor(rest_body_positions(skeleton, mapping))[None])


def _swaying(skeleton, frames=60, seed=0):
    """A smooth motion (frames at 60 fps) of every joint turning about its rest, the root walking forward."""
    from refm_opt import quaternion as quat
    from refm_opt.skeleton import Motion

    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None] / 60.0
    rotvec = 0.4 * np.sin(2 * np.pi * rng.uniform(0.5, 1.5, (1, skeleton.num_joints, 3)) * t
                          + rng.uniform(0, 2 * np.pi, (1, skeleton.num_joints, 3)))
    rotations = quat.multiply(np.broadcast_to(skeleton.rest_rotations, rotvec.shape[:2] + (4,)), quat.from_rotvec(rotvec))
    root = skeleton.offsets[0] + np.stack([0.1 * np.sin(3 * t[:, 0, 0]), 0.05 * np.cos(5 * t[:, 0, 0]),
                                           1.2 * t[:, 0, 0]], axis=-1)
    return Motion(rotations, root, 60.0)


def test_a_body_with_other_proportions_gives_the_same_features(demo_target):
    """Every bone (hips offsets, clavicles and feet included) of a Mixamo-named rig scaled on its own, the same
    local rotations and the root path scaled as a copy scales it (by the longer leg): the features do not
    change, though the positions do by decimetres."""
    from refm_opt.rig_edits import with_bone_scales

    sk = demo_target.skeleton
    motion = _swaying(sk)
    other = with_bone_scales(sk, np.random.default_rng(3).uniform(0.65, 1.4, sk.num_joints))
    P0, R0 = _motion_on(sk, motion)
    _, R1 = _motion_on(other, motion)
    P1, R1 = _motion_on(other, motion, float(longer_leg(R1) / longer_leg(R0)))
    assert float((P1 - P0).abs().max()) > 0.1
    f0, f1 = standard_body_features(P0, R0, 60.0), standard_body_features(P1, R1, 60.0)
    torch.testing.assert_close(f1, f0, atol=1e-6, rtol=0)  # the unit directions' epsilon (1e-4 leg lengths)
    assert float((window_features(P1, R1, 60.0)[0] - window_features(P0, R0, 60.0)[0]).abs().max()) > 0.1


def test_a_joint_the_rig_lacks_takes_its_childs_direction(demo_positions):
    """Spine1 placed on Spine (a rig without Spine1, as ``body_rig_joints`` reads it): the Spine1 bone takes the
    Spine2 bone's direction, so the standard spine still spans from the hips to the chest."""
    P, rest = demo_positions
    spine, spine1, spine2 = (BODY_JOINTS.index(n) for n in ("Spine", "Spine1", "Spine2"))
    P, rest = P.clone(), rest.clone()
    P[:, spine1], rest[spine1] = P[:, spine], rest[spine]
    f = standard_body_features(P[None], rest[None], 60.0)[0]
    torch.testing.assert_close(f[:, spine1, 3:6], f[:, spine2, 3:6], atol=1e-12, rtol=0)
    assert float(f[:, spine1, 3:6].norm(dim=-1).min()) == pytest.approx(1.0)


def test_encoder_is_heading_invariant_and_unit(demo_positions):
    torch.manual_seed(0)
    P, rest = demo_positions
    model = SemanticEncoderNet(EncoderConfig(layers=2, hidden=32, heads=2, mlp=64, embed_dim=16)).double().eval()
    with torch.no_grad():
        a = model(standard_body_features(P[None], rest[None], 60.0))
        b = model(standard_body_features(_yaw(P, -1.2, [0.5, 0, 2.0])[None], rest[None], 60.0))
        short = model(standard_body_features(P[None, :7], rest[None], 60.0))  # not a multiple of the patch
    torch.testing.assert_close(a, b, atol=1e-9, rtol=0)
    assert float(a.norm()) == pytest.approx(1.0) and short.shape == (1, 16)


def test_torch_forward_kinematics_matches_numpy(demo_clip):
    from refm_opt.mapping.rig_mapping import map_rig

    sk, m = demo_clip.skeleton, demo_clip.motion.frames(0, 12)
    mapping = map_rig(sk)
    joints = body_rig_joints(sk, mapping)
    got = torch_forward_positions(sk, joints, torch.tensor(m.rotations), torch.tensor(m.root_translation))
    np.testing.assert_allclose(got.numpy(), body_positions(sk, mapping, m), atol=1e-10)


def test_resample_and_windows():
    P = torch.arange(31, dtype=torch.float64)[:, None] * torch.ones(1, 3)  # value = frame index at 30 fps
    up = resample_frames(P, 30.0)
    assert up.shape[0] == 61 and torch.allclose(up[:, 0], torch.arange(61, dtype=torch.float64) / 2)
    assert resample_frames(P, 60.0) is P
    assert window_starts(59, 60) == [0] and window_starts(60, 60) == [0]
    assert window_starts(61, 60) == [0, 1] and window_starts(130, 60) == [0, 60, 70]
