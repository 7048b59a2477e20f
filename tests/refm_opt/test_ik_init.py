"""IK initialisation: identity on the source's own rig, still feet in contact, reach limits, symmetry."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.io.loaders import LoadedClip, LoadedTarget, load_clip
from refm_opt.kinematics import forward_kinematics, motion_world
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.retarget.contacts import clean_runs, pin_offsets
from refm_opt.retarget.ik_init import IKOptions, ik_retarget, plan_feet
from refm_opt.retarget.two_bone_ik import solve_two_bone
from refm_opt.skeleton import Motion, Skeleton

FPS = 60.0


def _self_target(clip) -> LoadedTarget:
    return LoadedTarget(clip.path, clip.skeleton, None, clip.motion, clip.bvh_channels, clip.unit)


def symmetric_skeleton(leg: float = 1.0, arm: float = 1.0, torso: float = 1.0) -> Skeleton:
    """A Mixamo-named T-pose skeleton, mirror-symmetric about x = 0, identity rest rotations."""
    joints = [("Hips", None, (0, 0.93 * leg, 0)), ("Spine", "Hips", (0, 0.1 * torso, 0)),
              ("Spine1", "Spine", (0, 0.12 * torso, 0)), ("Spine2", "Spine1", (0, 0.12 * torso, 0)),
              ("Neck", "Spine2", (0, 0.15 * torso, 0)), ("Head", "Neck", (0, 0.1, 0)), ("HeadTop_End", "Head", (0, 0.2, 0))]
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        joints += [(f"{side}Shoulder", "Spine2", (s * 0.05, 0.12 * torso, 0)), (f"{side}Arm", f"{side}Shoulder", (s * 0.12, 0, 0)),
                   (f"{side}ForeArm", f"{side}Arm", (s * 0.28 * arm, 0, 0)), (f"{side}Hand", f"{side}ForeArm", (s * 0.25 * arm, 0, 0)),
                   (f"{side}UpLeg", "Hips", (s * 0.09, -0.05, 0)), (f"{side}Leg", f"{side}UpLeg", (0, -0.42 * leg, 0)),
                   (f"{side}Foot", f"{side}Leg", (0, -0.40 * leg, 0)), (f"{side}ToeBase", f"{side}Foot", (0, -0.06, 0.12)),
                   (f"{side}Toe_End", f"{side}ToeBase", (0, 0, 0.06))]
    names = tuple(n for n, _, _ in joints)
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in joints])
    offsets = np.array([o for _, _, o in joints], float)
    is_end = np.array([n.endswith("_End") for n in names])
    return Skeleton(names, parents, offsets, quat.identity((len(names),)), is_end)


def _mirror(q: np.ndarray) -> np.ndarray:
    """Rotation mirrored through the x = 0 plane (wxyz)."""
    return q * np.array([1.0, 1.0, -1.0, -1.0])


def symmetric_motion(sk: Skeleton, T: int = 120, still_legs: bool = False) -> Motion:
    """Smooth mirror-symmetric motion: right limbs swing, left limbs mirror them, the spine only pitches."""
    t = np.arange(T)[:, None] / FPS
    rot = quat.identity((T, sk.num_joints))
    rng = np.random.default_rng(7)
    for j, name in enumerate(sk.names):
        amp = rng.uniform(0.1, 0.5, 3)
        freq = rng.uniform(0.5, 1.5, 3)
        rv = amp * np.sin(2 * np.pi * freq * t + rng.uniform(0, 6, 3))
        legs = any(k in name for k in ("UpLeg", "Leg", "Foot", "Toe"))
        if still_legs and (legs or name == "Hips"):
            continue
        if name.startswith("Right"):
            rot[:, j] = quat.from_rotvec(rv)
            rot[:, sk.index["Left" + name[5:]]] = _mirror(rot[:, j])
        elif not name.startswith("Left"):
            rot[:, j] = quat.from_rotvec(rv * [1.0, 0.0, 0.0])
    root = np.zeros((T, 3))
    root[:, 1] = sk.offsets[0, 1] + (0.0 if still_legs else 0.05 * np.sin(2 * np.pi * t[:, 0]))
    root[:, 2] = 0.0 if still_legs else 0.4 * t[:, 0]
    return Motion(rot, root, FPS)


def _clip(sk, motion) -> LoadedClip:
    return LoadedClip("synthetic.bvh", sk, motion, None, "m")


def test_own_skeleton_unchanged_without_pinning(demo_clip):
    opts = IKOptions(contacts=False)
    result = retarget(demo_clip, _self_target(demo_clip), RetargetOptions())
    pair = result.pair
    canon_motion = pair.source.motion  # onto its own rig, the canonical frame only turns the root
    out = ik_retarget(pair, canon_motion, opts)
    p_src, _ = motion_world(demo_clip.skeleton, canon_motion)
    p_out, _ = motion_world(demo_clip.skeleton, out)
    np.testing.assert_allclose(p_out, p_src, atol=1e-6)


def test_own_skeleton_unchanged_with_still_contacts():
    sk = symmetric_skeleton()
    clip = _clip(sk, symmetric_motion(sk, still_legs=True))
    result = retarget(clip, _self_target(clip), RetargetOptions(init="ik"))
    p_src, _ = motion_world(sk, clip.motion)
    p_out, _ = motion_world(sk, result.motion)
    np.testing.assert_allclose(p_out, p_src, atol=1e-6)


def _dilate(mask, n):
    return np.convolve(mask.astype(float), np.ones(2 * n + 1), mode="same") > 0


def _runs(mask):
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(int)))
    return list(zip(edges[0::2], edges[1::2]))


@pytest.mark.parametrize("which", ["demo", "cmu131"])
def test_contact_frames_keep_the_foot_still(which, demo_clip, demo_target, cmu131_path):
    clip = demo_clip if which == "demo" else load_clip(cmu131_path)
    result = retarget(clip, demo_target, RetargetOptions(init="ik"))
    pair = result.pair
    # Contact labels do not depend on the heading, so the uncanonicalised source gives the same ones.
    plans = plan_feet(pair, pair.source.motion)
    t_pos, _ = motion_world(demo_target.skeleton, result.motion)
    checked = 0
    for side, plan in plans.items():
        for name, contact in (("Foot", plan.heel), ("ToeBase", plan.toe & ~_dilate(plan.heel, 8))):
            j = pair.target.mapping.rig_index(side + name)
            for a, b in _runs(contact):
                run = t_pos[a:b, j]
                assert np.abs(run - run.mean(axis=0)).max() < 1e-3, (side, name, a, b)
                checked += name == "Foot"
    assert checked >= 4  # several steps or landings per foot


def test_ik_cuts_foot_skating_on_the_demo(demo_clip, demo_target):
    from evaluation.motion_metrics import foot_skating

    skate = {}
    for init in ("copy", "ik"):
        r = retarget(demo_clip, demo_target, RetargetOptions(init=init))
        source = (r.pair.source.skeleton, r.pair.source.mapping, r.pair.source.motion)
        skate[init] = foot_skating(demo_target.skeleton, r.pair.target.mapping, r.motion, source)
    print("foot skate during the source's contacts, copy / ik (m/s):", skate)
    assert skate["ik"] < 0.3 * skate["copy"]


def test_flat_foot_holds_the_toe_as_well_as_the_ankle(demo_clip, demo_target):
    """While heel and toe are both down, the toe stays at its pin (the copied foot orientation alone slid it)."""
    from refm_opt.kinematics import motion_world
    from refm_opt.retarget.ik_init import plan_feet

    r = retarget(demo_clip, demo_target, RetargetOptions(init="ik"))
    plans = plan_feet(r.pair, r.pair.source.motion)
    pos, _ = motion_world(demo_target.skeleton, r.motion)
    checked = 0
    for side, plan in plans.items():
        flat = plan.toe_aim > 1.0 - 1e-9
        toe = pos[:, r.pair.target.mapping.rig_index(side + "ToeBase")]
        assert flat.sum() > 10
        ankle = pos[flat, r.pair.target.mapping.rig_index(side + "Foot")]
        # on the ray from the pinned ankle to the toe's pin, at the foot's own length
        aim = plan.toe_target[flat] - ankle
        along = np.sum((toe[flat] - ankle) * aim, axis=1) / np.linalg.norm(aim, axis=1)
        np.testing.assert_allclose(along, np.linalg.norm(toe[flat] - ankle, axis=1), rtol=1e-6)
        steps = flat[1:] & flat[:-1]
        speed = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=1)[steps] * r.motion.fps
        assert speed.mean() < 0.01
        checked += 1
    assert checked == 2


def test_unreachable_targets_give_straight_finite_limbs():
    T = 4
    a = np.zeros((T, 3))
    b = np.tile([0.0, -0.4, 0.05], (T, 1))
    c = np.tile([0.0, -0.8, 0.0], (T, 1))
    target = np.array([[0.0, -5.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, 0, 0]])[:3]
    a, b, c = a[:3], b[:3], c[:3]
    hint = np.tile([0.0, 0.0, 1.0], (3, 1))
    d_root, d_mid, reached = solve_two_bone(a, b, c, target, hint)
    assert np.isfinite(d_root).all() and np.isfinite(d_mid).all() and np.isfinite(reached).all()
    b_new = a + quat.rotate(d_root, b - a)
    c_new = b_new + quat.rotate(d_mid, quat.rotate(d_root, c - b))
    np.testing.assert_allclose(c_new, reached, atol=1e-9)
    for k in range(2):  # out of reach: a straight limb pointing at the target
        u1, u2 = b_new[k] - a[k], c_new[k] - b_new[k]
        assert np.dot(u1, u2) / (np.linalg.norm(u1) * np.linalg.norm(u2)) > 1 - 1e-9
        direction = (target[k] - a[k]) / np.linalg.norm(target[k] - a[k])
        np.testing.assert_allclose((c_new[k] - a[k]) / np.linalg.norm(c_new[k] - a[k]), direction, atol=1e-9)


def test_reachable_target_is_reached_and_keeps_the_swivel(rng):
    a = np.zeros((1, 3))
    b = np.array([[0.0, -0.4, 0.1]])
    c = np.array([[0.0, -0.8, 0.0]])
    target = np.array([[0.1, -0.6, 0.05]])
    d_root, d_mid, reached = solve_two_bone(a, b, c, target, np.array([[0.0, 0.0, 1.0]]))
    b_new = a + quat.rotate(d_root, b - a)
    c_new = b_new + quat.rotate(d_mid, quat.rotate(d_root, c - b))
    np.testing.assert_allclose(c_new, target, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(b_new - a), np.linalg.norm(b - a), atol=1e-12)
    # The knee stays in the plane of the target direction and the old knee.
    normal = np.cross(target[0] - a[0], b[0] - a[0])
    assert abs(np.dot(b_new[0] - a[0], normal)) < 1e-9


@pytest.mark.parametrize("still", [False, True])
def test_symmetric_input_gives_symmetric_output(still):
    src = symmetric_skeleton()
    tgt = symmetric_skeleton(leg=1.25, arm=0.8, torso=1.1)
    clip = _clip(src, symmetric_motion(src, still_legs=still))
    target = LoadedTarget("target.bvh", tgt, None, None, None, "m")
    result = retarget(clip, target, RetargetOptions(init="ik"))
    pos, _ = motion_world(tgt, result.motion)
    assert np.isfinite(pos).all()
    for j, name in enumerate(tgt.names):
        if name.startswith("Left"):
            k = tgt.index["Right" + name[4:]]
            np.testing.assert_allclose(pos[:, j] * [-1, 1, 1], pos[:, k], atol=1e-6, err_msg=name)
        elif not name.startswith("Right"):
            np.testing.assert_allclose(pos[:, j, 0], 0.0, atol=1e-6, err_msg=name)


def test_feet_stay_above_the_floor_of_a_mesh_target(demo_clip, demo_target):
    m = demo_clip.motion
    root = m.root_translation.copy()
    root[60:64, 1] -= 0.1 * (root[:, 1].max() - root[:, 1].min() + 1.0)  # four frames sink well below the floor
    clip = LoadedClip(demo_clip.path, demo_clip.skeleton, Motion(m.rotations, root, m.fps), demo_clip.bvh_channels, demo_clip.unit)
    result = retarget(clip, demo_target, RetargetOptions(init="ik"))
    pos, _ = motion_world(demo_target.skeleton, result.motion)
    rest = demo_target.skeleton.rest_world[0]
    floor = demo_target.character.vertices[:, 1].min()
    g = result.pair.target.mapping.rig_index
    for name in ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"):
        assert pos[:, g(name), 1].min() >= rest[g(name), 1] - floor - 1e-6, name
    copy = retarget(clip, demo_target, RetargetOptions(init="copy"))
    cpos, _ = motion_world(demo_target.skeleton, copy.motion)
    assert cpos[60:64, g("LeftFoot"), 1].min() < rest[g("LeftFoot"), 1] - floor - 0.05  # copy does sink


def test_clean_runs_and_pins():
    mask = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 1, 1, 1, 1], bool)
    cleaned = clean_runs(mask, 2)
    np.testing.assert_array_equal(cleaned, [0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    free = np.cumsum(np.full((16, 3), 0.01), axis=0)
    offset, weight = pin_offsets(free, cleaned, 0.0, 2)
    pinned = free + weight[:, None] * offset
    assert np.ptp(pinned[1:7], axis=0).max() < 1e-12
    assert np.all(np.abs(np.diff(pinned, axis=0)) < 0.05)  # no jumps


def _clap_motion(sk: Skeleton, T: int = 60) -> Motion:
    """Arms swing forward and the forearms fold in until the wrists meet at frames 25-35 (a clap)."""
    rot = quat.identity((T, sk.num_joints))
    y = np.broadcast_to([0.0, 1.0, 0.0], (T, 3))
    swing = np.clip(np.sin(np.linspace(0, np.pi, T)) * 1.6, 0, np.pi / 2)
    lo, hi = np.zeros(T), np.full(T, np.pi / 2)
    for _ in range(40):  # bisect the forearm fold that brings the left wrist to x = 0 once the arms face forward
        fold = 0.5 * (lo + hi)
        rot[:, sk.index["LeftArm"]] = quat.from_axis_angle(y, -swing)
        rot[:, sk.index["LeftForeArm"]] = quat.from_axis_angle(y, -fold * swing / (np.pi / 2))
        pos, _ = forward_kinematics(sk, rot, np.tile(sk.offsets[0], (T, 1)))
        right_of_middle = pos[:, sk.index["LeftHand"], 0] > 0.0
        lo, hi = np.where(right_of_middle, fold, lo), np.where(right_of_middle, hi, fold)
    for name in ("Arm", "ForeArm"):
        rot[:, sk.index["Right" + name]] = _mirror(rot[:, sk.index["Left" + name]])
    return Motion(rot, np.tile(sk.offsets[0], (T, 1)), FPS)


def test_hand_relations_keep_a_clap():
    src = symmetric_skeleton()
    tgt = symmetric_skeleton(arm=0.7, torso=1.2)  # short arms: copied hands would stay apart
    clip = _clip(src, _clap_motion(src))
    s_pos, _ = motion_world(src, clip.motion)
    gap_s = np.linalg.norm(s_pos[:, src.index["LeftHand"]] - s_pos[:, src.index["RightHand"]], axis=-1)
    clap = gap_s < 0.01
    assert clap.sum() >= 5
    target = LoadedTarget("target.bvh", tgt, None, None, None, "m")
    gaps = {}
    for name, init in (("copy", "copy"), ("ik", "ik")):
        out = retarget(clip, target, RetargetOptions(init=init))
        pos, _ = motion_world(tgt, out.motion)
        gaps[name] = np.linalg.norm(pos[:, tgt.index["LeftHand"]] - pos[:, tgt.index["RightHand"]], axis=-1)
    assert gaps["copy"][clap].min() > 0.05  # copying leaves the short-armed hands apart
    assert gaps["ik"][clap].max() < 0.02  # the relation brings them together


def test_a_cut_splits_the_clip_and_pins_do_not_reach_across_it(demo_clip, demo_target):
    """A calibration frame metres away before the take: the take retargets as if it were alone."""
    from refm_opt.retarget.ik_init import segments

    take = retarget(demo_clip, demo_target, RetargetOptions(init="ik", frames="0:90")).pair
    motion = take.source.motion
    calib = motion.frames(0, 1)
    prefixed = Motion(np.concatenate([calib.rotations, motion.rotations]),
                      np.concatenate([calib.root_translation + [3.0, 0.0, -2.0], motion.root_translation]), motion.fps)
    assert segments(take, prefixed) == [(0, 1), (1, 91)]
    alone, joined = ik_retarget(take, motion), ik_retarget(take, prefixed)
    p_alone, _ = motion_world(demo_target.skeleton, alone)
    p_joined, _ = motion_world(demo_target.skeleton, joined)
    np.testing.assert_allclose(p_joined[1:], p_alone, atol=1e-9)
    assert segments(take, motion) == [(0, 90)]
