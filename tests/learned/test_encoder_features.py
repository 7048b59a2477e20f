"""Encoder inputs: heading- and place-free features, torch FK against NumPy FK, resampling and windows."""

import numpy as np
import pytest
import torch

from learned.encoder import EncoderConfig, SemanticEncoderNet, hop_distances
from learned.features import (
    BODY_JOINTS,
    BODY_PARENTS,
    body_positions,
    body_rig_joints,
    resample_frames,
    rest_body_positions,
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


def test_encoder_is_heading_invariant_and_unit(demo_positions):
    torch.manual_seed(0)
    P, rest = demo_positions
    model = SemanticEncoderNet(EncoderConfig(layers=2, hidden=32, heads=2, mlp=64, embed_dim=16)).double().eval()
    with torch.no_grad():
        a = model(*window_features(P[None], rest[None], 60.0))
        b = model(*window_features(_yaw(P, -1.2, [0.5, 0, 2.0])[None], rest[None], 60.0))
        short = model(*window_features(P[None, :7], rest[None], 60.0))  # not a multiple of the patch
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
