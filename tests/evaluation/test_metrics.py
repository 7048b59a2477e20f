"""Metrics: analytic penetration cases, fast vs naive Pen, Curv, MSE, foot skating, bootstrap."""

import numpy as np
import pytest

from evaluation.dataset import cluster_bootstrap, paired_deltas, summary_table
from evaluation.motion_metrics import SKATE_HEIGHT, curvature, foot_skating, foot_skating_weighted, position_error
from refm_opt.rig_measures import rig_height
from evaluation.penetration import PenetrationMetric, penetration_naive
from refm_opt import quaternion as quat
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.skeleton import Character, Motion
from capsules import arm_poses, body_with_arm, capsule, rest_frames


@pytest.mark.parametrize("depth", [0.08, 0.15])
def test_intersecting_capsules_give_the_inside_fraction(demo_target, depth):
    ch, m, expected, _ = body_with_arm(demo_target.skeleton, depth)
    metric = PenetrationMetric(ch, m, workers=1)
    pos, rot = rest_frames(ch.skeleton)
    result = metric.evaluate_world(pos, rot)
    assert expected > 0.05
    assert result.pen == pytest.approx(expected, abs=0.03)


def test_pen_grows_with_depth(demo_target):
    pens = []
    for depth in np.linspace(-0.05, 0.2, 6):  # from a 5 cm gap to 20 cm deep
        ch, m, _, _ = body_with_arm(demo_target.skeleton, depth)
        pos, rot = rest_frames(ch.skeleton)
        pens.append(PenetrationMetric(ch, m, workers=1).evaluate_world(pos, rot).pen)
    assert pens[0] < 0.01
    assert all(b >= a for a, b in zip(pens, pens[1:])) and pens[-1] > pens[1] + 0.1


def test_mirrored_poses_give_equal_pen(demo_target):
    results = []
    for side in ("Left", "Right"):
        ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.1, side)
        pos, rot = rest_frames(ch.skeleton)
        results.append(PenetrationMetric(ch, m, workers=1).evaluate_world(pos, rot))
    assert results[0].pen == pytest.approx(results[1].pen, abs=0.01)


def test_fast_matches_naive(demo_target, rng):
    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.1)
    metric = PenetrationMetric(ch, m, workers=1)
    sk = ch.skeleton
    T = 4
    rot = np.broadcast_to(sk.rest_rotations, (T, sk.num_joints, 4)).copy()
    arm = m.rig_index("LeftArm")
    for t in range(T):  # swing the arm into and out of the torso
        turn = quat.from_axis_angle(np.array([0.0, 0, 1.0]), rng.uniform(-0.6, 0.6))
        rot[t, arm] = quat.multiply(turn, rot[t, arm])
    pos, wrot = forward_kinematics(sk, rot, np.broadcast_to(sk.offsets[0], (T, 3)))
    fast = metric.evaluate_world(pos, wrot)
    naive, naive_strict, naive_limb = penetration_naive(metric, pos, wrot)
    np.testing.assert_allclose(fast.per_frame, naive, atol=1e-12)
    np.testing.assert_allclose(fast.per_frame_strict, naive_strict, atol=1e-12)
    np.testing.assert_allclose(fast.per_frame_limb, naive_limb, atol=1e-12)
    metric2 = PenetrationMetric(ch, m, workers=2)
    np.testing.assert_allclose(metric2.evaluate_world(pos, wrot).per_frame, naive, atol=1e-12)


def _split_along_a_seam(ch: Character, move: np.ndarray) -> Character:
    """``ch`` with the faces ``move`` (F,) bool given copies of their vertices (a UV seam where they meet the
    others): the same surface, by position."""
    used_by_moved = np.unique(ch.faces[move])
    copy_of = np.full(ch.num_vertices, -1)
    copy_of[used_by_moved] = ch.num_vertices + np.arange(used_by_moved.size)
    faces = ch.faces.copy()
    faces[move] = copy_of[ch.faces[move]]
    stack = lambda a: np.concatenate([a, a[used_by_moved]])  # noqa: E731
    return Character(ch.name, ch.skeleton, stack(ch.vertices), faces, stack(ch.skin_joints), stack(ch.skin_weights))


def test_a_seam_through_the_reference_surface_changes_no_pen_figure(demo_target, demo_clip):
    """Vertices split along a UV seam are one surface: same normals, no open border (strict Pen used to skip
    every hit there)."""
    from refm_opt.body_regions import PARTS, body_regions
    from refm_opt.pipeline import RetargetOptions, retarget

    ch, m = demo_target.character, map_rig(demo_target.skeleton)
    torso = body_regions(ch, m).parts == PARTS.index("torso")  # a reference part of every query group, never queried
    centre = ch.vertices[ch.faces].mean(axis=1)
    move = np.all(torso[ch.faces], axis=1) & (centre[:, 0] > np.median(centre[:, 0]))
    cut = _split_along_a_seam(ch, move)
    assert cut.num_vertices > ch.num_vertices + 50
    motion = retarget(demo_clip, demo_target, RetargetOptions(frames="0:24")).motion
    whole = PenetrationMetric(ch, m, workers=1).evaluate(motion)
    seamed = PenetrationMetric(cut, m, workers=1).evaluate(motion)
    assert whole.pen_strict > 0  # the cut can change something
    for got, want in ((seamed.per_frame, whole.per_frame), (seamed.per_frame_strict, whole.per_frame_strict),
                      (seamed.per_frame_limb, whole.per_frame_limb)):
        np.testing.assert_array_equal(got, want)


def test_character_rest_pose_floor(demo_target):
    metric = PenetrationMetric(demo_target.character, map_rig(demo_target.skeleton))
    pen, strict, _ = metric.rest_floor()
    print(f"rest-pose floor of the demo character: Pen {pen:.4f}, strict {strict:.4f}")
    assert pen < 0.15  # the open-ring artefact the strict variant removes
    assert strict < 0.005


# Every per-frame array of a ``PenResult`` with its flags kept.
PEN_ARRAYS = ("per_frame", "per_frame_strict", "per_frame_limb", "penetrating", "penetrating_strict", "lowest",
              "hit_reference")


def _moving(skeleton, T, fps, root_fn):
    t = np.arange(T) / fps
    rot = np.broadcast_to(skeleton.rest_rotations, (T, skeleton.num_joints, 4))
    return Motion(rot, skeleton.offsets[0] + root_fn(t), fps)


def test_curvature_of_constant_acceleration(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    motion = _moving(sk, 30, 60.0, lambda t: np.stack([0 * t, 0.5 * 2.0 * t**2, 0 * t], axis=1))
    assert curvature(sk, m, motion) == pytest.approx(2.0, rel=1e-6)


def test_foot_skating(demo_target):
    """Zero for a foot pinned during the source's contacts, the slide speed for a sliding one; cuts not counted."""
    sk = demo_target.skeleton
    m = map_rig(sk)
    still = _moving(sk, 20, 30.0, lambda t: np.zeros((t.size, 3)))
    sliding = _moving(sk, 20, 30.0, lambda t: np.stack([0.5 * t, 0 * t, 0 * t], axis=1))
    planted = (sk, m, still)  # the source stands: its feet are in contact on every frame
    assert foot_skating(sk, m, still, planted) == pytest.approx(0.0, abs=1e-9)
    assert foot_skating(sk, m, sliding, planted) == pytest.approx(0.5, rel=1e-6)
    # The source itself slides at 0.5 m/s (faster than the detector's threshold): no contact, nothing counts.
    assert foot_skating(sk, m, sliding, (sk, m, sliding)) == 0.0
    assert foot_skating(sk, m, sliding, None) is None
    # A jump of 2 m between two frames (a cut, e.g. from a calibration pose) is not sliding.
    jump = _moving(sk, 20, 30.0, lambda t: np.stack([0.5 * t + 2.0 * (t > 0.3), 0 * t, 0 * t], axis=1))
    assert foot_skating(sk, m, jump, planted) == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="source's frames"):
        foot_skating(sk, m, still, (sk, m, still.frames(0, 10)))


def test_height_weighted_foot_skating(demo_target):
    """Full weight at standing height, none from ``SKATE_HEIGHT`` (scaled) up, no contact detector involved."""
    sk = demo_target.skeleton
    m = map_rig(sk)
    floor = float(demo_target.character.vertices[:, 1].min())
    still = _moving(sk, 20, 30.0, lambda t: np.zeros((t.size, 3)))
    sliding = _moving(sk, 20, 30.0, lambda t: np.stack([0.5 * t, 0 * t, 0 * t], axis=1))
    lifted = _moving(sk, 20, 30.0, lambda t: np.stack([0.5 * t, 0 * t + 2 * SKATE_HEIGHT, 0 * t], axis=1))
    half = _moving(sk, 20, 30.0, lambda t: np.stack([0.5 * t, 0 * t + 0.5 * SKATE_HEIGHT, 0 * t], axis=1))
    assert foot_skating_weighted(sk, m, still, floor) == pytest.approx(0.0, abs=1e-9)
    assert foot_skating_weighted(sk, m, sliding, floor) == pytest.approx(0.5, rel=1e-6)
    assert foot_skating_weighted(sk, m, lifted, floor) == 0.0
    H = SKATE_HEIGHT * rig_height(sk, m) / 1.7
    expected = 0.5 * (2.0 - 2.0 ** (0.5 * SKATE_HEIGHT / H))
    assert foot_skating_weighted(sk, m, half, floor) == pytest.approx(expected, rel=1e-6)


def test_position_error(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    a = _moving(sk, 10, 30.0, lambda t: np.zeros((t.size, 3)))
    b = _moving(sk, 10, 30.0, lambda t: np.tile([0.1, 0.0, 0.0], (t.size, 1)))
    assert position_error(sk, m, a, sk, m, a) == 0.0
    h = rig_height(sk, m)
    assert 1.4 < h < 1.9
    assert position_error(sk, m, b, sk, m, a) == pytest.approx(0.1 / h, rel=1e-9)


def test_cluster_bootstrap_and_paired_deltas(rng):
    clusters = np.repeat(np.arange(5), 10)
    assert cluster_bootstrap(np.full(50, 0.3), clusters, 500) == pytest.approx((0.3, 0.3))
    deltas = rng.normal(0.0, 1.0, 50) + clusters * 0.5  # between-cluster spread dominates
    lo, hi = cluster_bootstrap(deltas, clusters, 2000)
    assert lo < deltas.mean() < hi and hi - lo > 0.5
    rows = []
    for c in range(5):
        for s in range(4):
            rows.append({"ok": True, "source": f"s{s}", "target": f"c{c}", "method": "copy", "pen": 0.2})
            rows.append({"ok": True, "source": f"s{s}", "target": f"c{c}", "method": "direct", "pen": 0.15})
    d = paired_deltas(rows, "copy", "pen", 200)[0]
    assert d["delta"] == pytest.approx(-0.05) and d["relative"] == pytest.approx(-0.25) and d["clusters"] == 5
    table = summary_table(rows, "method")
    assert "| copy | 20 |" in table and "0.2000" in table


def test_render_and_plot(tmp_path, demo_target):
    from evaluation.render import plot_pen_over_time, render_frames

    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.1)
    sk = ch.skeleton
    motion = Motion(np.broadcast_to(sk.rest_rotations, (3, sk.num_joints, 4)), np.tile(sk.offsets[0], (3, 1)), 30.0)
    metric = PenetrationMetric(ch, m, workers=1)
    results = render_frames(ch, {"rest": motion}, [0, 2], metric, tmp_path / "f.png")
    plot_pen_over_time(results, 30.0, tmp_path / "p.png")
    assert (tmp_path / "f.png").stat().st_size > 1000 and (tmp_path / "p.png").stat().st_size > 1000
    assert results["rest"].pen > 0.05


def test_limb_pen_leaves_the_head_group_out(demo_target):
    """Limb Pen equals Pen on a mesh with no head group; a head sunk into the torso raises Pen, not limb Pen."""
    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.1)
    pos, rot = rest_frames(ch.skeleton, 2)
    armed = PenetrationMetric(ch, m, workers=1).evaluate_world(pos, rot)
    assert armed.pen > 0.05
    assert armed.pen_limb == armed.pen and np.array_equal(armed.per_frame_limb, armed.per_frame)
    spine = ch.skeleton.rest_world[0][m.rig_index("Spine1")]
    head = capsule(0.08, 0.1, 1, spine + np.array([0.0, 0.42, 0.0]))  # its bottom sunk into the torso's top
    verts = np.concatenate([ch.vertices, head.vertices])
    faces = np.concatenate([ch.faces, head.faces + len(ch.vertices)])
    joints = np.concatenate([ch.skin_joints, np.full((len(head.vertices), 1), m.rig_index("Head"))])
    with_head = Character("capsules+head", ch.skeleton, verts, faces, joints, np.ones((len(verts), 1)))
    metric = PenetrationMetric(with_head, m, workers=1)
    both = metric.evaluate_world(pos, rot)
    assert list(metric.groups) == ["left_arm", "head"]
    assert both.pen_limb == pytest.approx(armed.pen_limb)
    n_all, _, n_limb = metric.num_query
    head_hits = both.pen * n_all - both.pen_limb * n_limb
    assert head_hits > 0.1 * (n_all - n_limb)  # counted by Pen only


def test_metrics_by_frame_chunks_equal_one_pass(demo_target, demo_clip, monkeypatch):
    """Long clips are evaluated by chunks of frames (bounded memory): every metric is that of one pass."""
    from refm_opt import chunks
    from refm_opt.pipeline import RetargetOptions, retarget
    from evaluation.metrics import MotionEvaluator

    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:40"))
    pair = result.pair
    evaluator = MotionEvaluator(demo_target.character, pair.target.mapping)
    source = (pair.source.skeleton, pair.source.mapping, pair.source.motion)
    one_pass = evaluator.evaluate(result.motion, source)
    flags = evaluator.pen.evaluate(result.motion, keep_flags=True)
    monkeypatch.setattr(chunks, "FRAME_CHUNK", 7)  # 6 chunks, the last one short
    assert evaluator.evaluate(result.motion, source) == one_pass
    chunked = evaluator.pen.evaluate(result.motion, keep_flags=True)
    for name in PEN_ARRAYS:
        np.testing.assert_array_equal(getattr(chunked, name), getattr(flags, name))


def test_frames_shared_with_forked_workers_give_the_in_process_result(demo_target, demo_clip, monkeypatch):
    """With two workers the frames are shared between forked processes, in more spans than workers: the same
    per-frame figures, hits and heights as one process."""
    import evaluation.penetration as penetration
    from refm_opt.pipeline import RetargetOptions, retarget

    monkeypatch.setattr(penetration, "TASK_FRAMES", 8)  # 5 spans of 8 frames for the 2 workers
    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:40"))
    ch, m = demo_target.character, result.pair.target.mapping
    one = PenetrationMetric(ch, m, workers=1).evaluate(result.motion, keep_flags=True)
    two = PenetrationMetric(ch, m, workers=2).evaluate(result.motion, keep_flags=True)
    assert result.motion.num_frames >= 16 and one.per_frame.min() < one.per_frame.max()  # forks; frames differ
    for name in PEN_ARRAYS:
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name))


def test_nearest_vertices_on_any_part_give_the_naive_figures(demo_target):
    """A head in front of the left arm and a leg beside the head, the left arm swung through both, frame after
    frame (each frame's search starts from the last one's answers): the nearest vertices lie on other parts
    than the torso for some points, and the figures are the naive ones."""
    from refm_opt.body_regions import PARTS
    from refm_opt.skinning import skin_with_normals

    sk = demo_target.skeleton
    m = map_rig(sk)
    spine = sk.rest_world[0][m.rig_index("Spine1")]
    shapes = [(capsule(0.15, 0.5, 1, spine), "Spine1"),
              (capsule(0.05, 0.3, 0, spine + [0.3, 0.0, 0.0]), "LeftArm"),
              (capsule(0.08, 0.1, 1, spine + [0.3, 0.0, 0.12]), "Head"),  # in front of the left arm, into it
              (capsule(0.06, 0.3, 1, spine + [0.3, 0.0, 0.27]), "LeftUpLeg")]  # beside the head
    verts = np.concatenate([s.vertices for s, _ in shapes])
    faces = np.concatenate([s.faces + sum(len(t.vertices) for t, _ in shapes[:i]) for i, (s, _) in enumerate(shapes)])
    joints = np.concatenate([np.full((len(s.vertices), 1), m.rig_index(j)) for s, j in shapes])
    ch = Character("capsules", sk, verts, faces, joints, np.ones((len(verts), 1)))
    metric = PenetrationMetric(ch, m, workers=1)
    rot, roots = arm_poses(sk, m, [0.0, 0.3, -0.3, 0.6])
    pos, wrot = forward_kinematics(sk, rot, roots)
    fast = metric.evaluate_world(pos, wrot)
    naive = penetration_naive(metric, pos, wrot)
    for got, want in zip((fast.per_frame, fast.per_frame_strict, fast.per_frame_limb), naive):
        np.testing.assert_allclose(got, want, atol=1e-12)
    # The head and the leg hold the nearest vertices for some points (brute force, first frame).
    posed = skin_with_normals(ch, pos[:1], wrot[:1], metric.rest_normals)[0][0]
    for group, part in (("left_arm", "head"), ("head", "left_leg")):
        sets = metric.groups[group]
        ref = np.concatenate([metric.part_index[k] for k in sets.parts if k != sets.junction])
        d = np.linalg.norm(posed[sets.query][:, None] - posed[ref][None], axis=2)
        assert np.any(metric.regions.parts[ref[d.argmin(axis=1)]] == PARTS.index(part)), (group, part)
    assert fast.pen > 0 and fast.pen_strict > 0
