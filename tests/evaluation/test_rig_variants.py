"""Rig variants: the same body bound in another rest pose, or with other bone-local axes."""

import numpy as np
import pytest

from evaluation.rig_variants import rig_variants, with_rest_arms, with_rotated_frames
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.skinning import skin_vertices


def _arm_drop_deg(skeleton, mapping, side):
    pos = skeleton.rest_world[0]
    d = pos[mapping.rig_index(f"{side}ForeArm")] - pos[mapping.rig_index(f"{side}Arm")]
    return np.degrees(np.arcsin(-d[1] / np.linalg.norm(d)))


@pytest.mark.parametrize("degrees", [-10.0, 0.0, 20.0, 45.0])
def test_rest_arms_turn_both_arms_and_rebind_the_same_body(demo_target, degrees):
    ch = demo_target.character
    m = map_rig(ch.skeleton)
    variant = with_rest_arms(ch, m, degrees)
    for side in ("Left", "Right"):
        assert _arm_drop_deg(variant.skeleton, m, side) == pytest.approx(degrees, abs=1e-6)
    # The new bind mesh is the old one posed into the new rest by its own skinning.
    pos, rot = forward_kinematics(ch.skeleton, variant.skeleton.rest_rotations[None], ch.skeleton.offsets[:1], None)
    np.testing.assert_allclose(variant.vertices, skin_vertices(ch, pos, rot)[0], atol=1e-12)
    # Vertices no arm joint drives do not move.
    sk = ch.skeleton
    arm_joints = {m.rig_index("LeftArm"), m.rig_index("RightArm")}
    for j in range(sk.num_joints):  # parents come first
        if sk.parents[j] in arm_joints:
            arm_joints.add(j)
    still = ~np.any(np.isin(ch.skin_joints, list(arm_joints)) & (ch.skin_weights > 0), axis=1)
    assert still.sum() > 1000
    np.testing.assert_allclose(variant.vertices[still], ch.vertices[still], atol=1e-9)


def test_rotated_frames_keep_the_rest_geometry_and_any_pose(demo_target):
    ch = demo_target.character
    variant = with_rotated_frames(ch, seed=3)
    sk, vk = ch.skeleton, variant.skeleton
    np.testing.assert_allclose(vk.rest_world[0], sk.rest_world[0], atol=1e-12)
    assert np.abs(np.abs(np.sum(vk.rest_rotations * sk.rest_rotations, axis=-1)) - 1.0).max() > 0.1  # frames turned
    np.testing.assert_array_equal(variant.vertices, ch.vertices)


def test_the_measured_set(demo_target):
    ch = demo_target.character
    variants = rig_variants(ch, map_rig(ch.skeleton))
    assert set(variants) == {"t-pose", "arms-10", "arms-20", "arms+10", "a-pose", "rotated-frames"}
