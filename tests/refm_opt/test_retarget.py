"""Copy retargeting: identity on the source's own rig, independence of bone-local frames, T-pose alignment."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.canonical import SIDES
from refm_opt.io.loaders import LoadedTarget, load_clip, load_target
from refm_opt.kinematics import motion_world
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.reference_pose import CANONICAL_DIRECTIONS
from refm_opt.skeleton import Character, Motion, Skeleton

LIMBS = [(s + a, s + b) for s in SIDES for a, b in (("Arm", "ForeArm"), ("ForeArm", "Hand"), ("UpLeg", "Leg"), ("Leg", "Foot"))]


def _self_target(clip) -> LoadedTarget:
    return LoadedTarget(clip.path, clip.skeleton, None, clip.motion, clip.bvh_channels, clip.unit)


@pytest.mark.parametrize("which", ["demo", "cmu131"])
def test_retarget_onto_own_skeleton_reproduces_source(which, demo_clip, cmu131_path):
    clip = demo_clip if which == "demo" else load_clip(cmu131_path)
    result = retarget(clip, _self_target(clip), RetargetOptions())
    p_src, _ = motion_world(clip.skeleton, clip.motion)
    p_out, _ = motion_world(clip.skeleton, result.motion)
    np.testing.assert_allclose(p_out, p_src, atol=1e-6)


def _rotated_local_frames(target: LoadedTarget, rng) -> LoadedTarget:
    """The same character with random bone-local frames (same rest geometry)."""
    sk = target.skeleton
    pos, _ = sk.rest_world
    new_world = quat.normalize(rng.normal(size=(sk.num_joints, 4)))
    par = sk.parents
    offsets = pos.copy()
    offsets[1:] = quat.rotate(quat.conjugate(new_world[par[1:]]), pos[1:] - pos[par[1:]])
    rest = new_world.copy()
    rest[1:] = quat.multiply(quat.conjugate(new_world[par[1:]]), new_world[1:])
    sk2 = Skeleton(sk.names, par, offsets, rest, sk.is_end)
    ch = target.character
    ch2 = Character(ch.name, sk2, ch.vertices, ch.faces, ch.skin_joints, ch.skin_weights)
    np.testing.assert_allclose(sk2.rest_world[0], pos, atol=1e-9)
    return LoadedTarget(target.path, sk2, ch2)


def test_rotated_bone_local_frames_give_same_world_positions(demo_clip, demo_target, rng):
    a = retarget(demo_clip, demo_target, RetargetOptions())
    other = _rotated_local_frames(demo_target, rng)
    b = retarget(demo_clip, other, RetargetOptions())
    pa, _ = motion_world(demo_target.skeleton, a.motion)
    pb, _ = motion_world(other.skeleton, b.motion)
    np.testing.assert_allclose(pb, pa, atol=1e-6)


def _with_t_pose_frame(clip, reference_local):
    m = clip.motion
    rot = np.concatenate([reference_local[None], m.rotations])
    tr = np.concatenate([m.root_translation[:1], m.root_translation])
    return clip.__class__(clip.path, clip.skeleton, Motion(rot, tr, m.fps), clip.bvh_channels, clip.unit)


@pytest.mark.parametrize("which", ["demo", "cmu131"])
def test_t_pose_frame_becomes_t_pose_on_a_pose_target(which, demo_clip, demo_target, cmu131_path):
    clip = demo_clip if which == "demo" else load_clip(cmu131_path)
    # The source's own T-pose (its reference pose), prepended as frame 0.
    first = retarget(clip, demo_target, RetargetOptions())
    t_clip = _with_t_pose_frame(clip, first.pair.source_ref.local_rotations)
    result = retarget(t_clip, demo_target, RetargetOptions())
    assert abs(result.report["heading_deg"]) < 0.1  # it faces +Z
    pos, _ = motion_world(demo_target.skeleton, result.motion)
    g = result.pair.target.mapping.rig_index
    for a, b in LIMBS:
        d = pos[0, g(b)] - pos[0, g(a)]
        angle = np.degrees(np.arccos(np.dot(d / np.linalg.norm(d), CANONICAL_DIRECTIONS[a])))
        assert angle < 2.0, (a, b, angle)
    # The target's rest pose is an A-pose: the arms really moved.
    rest = demo_target.skeleton.rest_world[0]
    d = rest[g("LeftForeArm")] - rest[g("LeftArm")]
    assert np.degrees(np.arccos(np.dot(d / np.linalg.norm(d), [1.0, 0, 0]))) > 20.0


def test_output_keeps_target_names_rest_and_extra_joints(demo_clip, shared_data):
    target = load_target(shared_data / "characters" / "quaternius" / "Superhero_Female_FullBody.gltf")
    result = retarget(demo_clip, target, RetargetOptions())
    assert result.motion.num_joints == target.skeleton.num_joints
    root = target.skeleton.index["root"]  # an extra joint: keeps its rest rotation, turned to the clip's heading
    turn = quat.multiply(result.motion.rotations[:, root], quat.conjugate(target.skeleton.rest_rotations[root]))
    heading = quat.yaw_quaternion(np.deg2rad(result.report["heading_deg"]))
    assert np.all(quat.angle_between(turn, heading) < 1e-9)
    # Hips follow the source hips scaled by the hip-height ratio: stride shrinks with the legs.
    ps, _ = motion_world(demo_clip.skeleton, demo_clip.motion)
    pt, _ = motion_world(target.skeleton, result.motion)
    hs = result.pair.source.mapping.rig_index("Hips")
    ht = result.pair.target.mapping.rig_index("Hips")
    ratio = result.pair.target_ref.hips_height / result.pair.source_ref.hips_height
    travel_s = np.linalg.norm(ps[-1, hs, [0, 2]] - ps[0, hs, [0, 2]])
    travel_t = np.linalg.norm(pt[-1, ht, [0, 2]] - pt[0, ht, [0, 2]])
    assert travel_t == pytest.approx(ratio * travel_s, rel=1e-6)
