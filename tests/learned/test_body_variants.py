"""Training bodies: segments scaled as drawn, joints dropped, the rig still maps and retargets."""

import numpy as np
import pytest

from learned.body_variants import EXTREME_SCALE, SEGMENTS, TRAIN_SCALE, BodyVariant, apply_variant, sample_variant
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.pipeline import RetargetOptions, retarget


def _length(sk, m, a, b):
    pos = sk.rest_world[0]
    return np.linalg.norm(pos[m.rig_index(b)] - pos[m.rig_index(a)])


def test_variant_scales_its_segments_and_drops_joints(demo_target, demo_clip):
    base = demo_target.skeleton
    mb = map_rig(base)
    scales = {s: 1.0 for s in SEGMENTS} | {"left_shin": 1.3, "right_upper_arm": 0.7}
    variant = BodyVariant(tuple(scales.items()), arms_degrees=40.0, drop=("Neck", "fingers"))
    out = apply_variant(demo_target, variant, "v")
    m = map_rig(out.skeleton)
    assert _length(out.skeleton, m, "LeftLeg", "LeftFoot") == pytest.approx(1.3 * _length(base, mb, "LeftLeg", "LeftFoot"))
    assert _length(out.skeleton, m, "RightArm", "RightForeArm") == pytest.approx(
        0.7 * _length(base, mb, "RightArm", "RightForeArm"))
    assert _length(out.skeleton, m, "RightLeg", "RightFoot") == pytest.approx(_length(base, mb, "RightLeg", "RightFoot"))
    assert m.rig_index("Neck") < 0 and m.rig_index("LeftHandIndex1") < 0
    assert out.skeleton.num_joints < base.num_joints - 30
    result = retarget(demo_clip, out, RetargetOptions(init="copy"))
    assert np.all(np.isfinite(result.motion.rotations))


def test_sampled_scales_lie_in_their_ranges():
    rng = np.random.default_rng(0)
    for _ in range(20):
        train = np.array([f for _, f in sample_variant(rng).scales])
        assert np.all((train >= TRAIN_SCALE[0] - 1e-4) & (train <= TRAIN_SCALE[1] + 1e-4))
        extreme = np.abs(np.array([f for _, f in sample_variant(rng, extreme=True).scales]) - 1.0)
        assert np.all((extreme >= EXTREME_SCALE[0] - 1e-4) & (extreme <= EXTREME_SCALE[1] + 1e-4))
