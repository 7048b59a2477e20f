"""Rest-skeleton edits: bones scaled, joints removed (kept joints keep their rest pose), a joint's rest turned."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.errors import InputError
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.rig_edits import with_arms_below_horizontal, with_bone_scales, with_world_turn, without_joints


def test_removed_joints_leave_every_kept_joint_where_it_was(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    drop = {m.rig_index("Spine1"), m.rig_index("Neck")}
    out = without_joints(sk, drop)
    kept = [j for j in range(sk.num_joints) if j not in drop]
    assert out.names == tuple(sk.names[j] for j in kept)
    pos, rot = sk.rest_world
    new_pos, new_rot = out.rest_world
    np.testing.assert_allclose(new_pos, pos[kept], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(new_rot * rot[kept], axis=1)), 1.0, atol=1e-12)
    head = out.index[sk.names[m.rig_index("Head")]]
    assert out.names[out.parents[head]] == sk.names[m.rig_index("Spine2")]
    with pytest.raises(InputError, match="root"):
        without_joints(sk, {0})


def test_bone_scales_stretch_only_the_scaled_bone(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    elbow, hand = m.rig_index("LeftForeArm"), m.rig_index("LeftHand")
    factors = np.ones(sk.num_joints)
    factors[hand] = 1.3  # the forearm bone
    pos, new = sk.rest_world[0], with_bone_scales(sk, factors).rest_world[0]
    assert np.linalg.norm(new[hand] - new[elbow]) == pytest.approx(1.3 * np.linalg.norm(pos[hand] - pos[elbow]))
    np.testing.assert_allclose(new[elbow], pos[elbow], atol=1e-12)
    with pytest.raises(InputError):
        with_bone_scales(sk, np.zeros(sk.num_joints))


def test_world_turn_swings_the_subtree_about_the_joint(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    arm = m.rig_index("RightArm")
    turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.3)
    pos, new = sk.rest_world[0], with_world_turn(sk, arm, turn).rest_world[0]
    np.testing.assert_allclose(new[arm], pos[arm], atol=1e-12)
    hand = m.rig_index("RightHand")
    np.testing.assert_allclose(new[hand] - new[arm], quat.rotate(turn, pos[hand] - pos[arm]), atol=1e-12)
    lowered = with_arms_below_horizontal(sk, m, 30.0).rest_world[0]
    for side in ("Left", "Right"):
        d = lowered[m.rig_index(f"{side}ForeArm")] - lowered[m.rig_index(f"{side}Arm")]
        assert np.degrees(np.arcsin(-d[1] / np.linalg.norm(d))) == pytest.approx(30.0, abs=1e-9)
