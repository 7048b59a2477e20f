"""The Pen breakdown: hit kinds add up to the metric's own count, each kind is told apart, runs resume."""

import json

import numpy as np

from evaluation.pen_breakdown import hit_kind_counts, reachable_shares, report, run
from evaluation.penetration import PenConfig, PenetrationMetric
from refm_opt.body_regions import PARTS
from refm_opt.skeleton import Character
from capsules import body_with_arm, rest_frames


def test_kinds_add_up_to_standard_pen(demo_target):
    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.12)
    metric = PenetrationMetric(ch, m, workers=1)
    pos, rot = rest_frames(ch.skeleton)
    result = metric.evaluate_world(pos, rot, keep_flags=True)
    counts = hit_kind_counts(metric, result.hit_reference)
    assert set(counts) == set(metric.groups)
    total = sum(n for kinds in counts.values() for n in kinds.values())
    assert total / (pos.shape[0] * metric.num_query[0]) == result.pen
    arm = metric.groups["left_arm"]
    assert counts["left_arm"]["near"] == int(result.penetrating[:, arm.query[~arm.strict_query]].sum())
    # An arm capsule inside a closed torso capsule: its far hits are all of the kind the strict variant keeps.
    assert counts["left_arm"]["other"] > 0
    assert counts["left_arm"]["junction"] == counts["left_arm"]["border"] == 0
    assert (result.penetrating[:, metric.query_ids] == (result.hit_reference >= 0)).all()


def test_each_kind_is_told_apart(demo_target):
    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.12)
    # Skin the arm-side half of the torso to the clavicle: the left arm's junction part, cut open along x = centre.
    spine_x = ch.skeleton.rest_world[0][m.rig_index("Spine1")][0]
    joints = ch.skin_joints.copy()
    torso = joints[:, 0] == m.rig_index("Spine1")
    joints[torso & (ch.vertices[:, 0] > spine_x + 0.02), 0] = m.rig_index("LeftShoulder")
    ch = Character("capsules", ch.skeleton, ch.vertices, ch.faces, joints, ch.skin_weights)
    metric = PenetrationMetric(ch, m, PenConfig(query_radius=1.0), workers=1)  # a quarter of the arm in the near band
    arm = metric.groups["left_arm"]
    cols = np.flatnonzero(metric.query_group_index == list(metric.groups).index("left_arm"))
    far_cols, near_cols = cols[arm.strict_query], cols[~arm.strict_query]
    junction_v = np.flatnonzero(metric.regions.parts == PARTS.index("left_shoulder"))[0]
    border_v = np.flatnonzero(arm.border)[0]
    other_v = np.flatnonzero(~arm.border & (metric.regions.parts == PARTS.index("torso")))[0]
    hits = np.full((1, metric.query_ids.size), -1, np.int32)
    hits[0, far_cols[:3]] = junction_v
    hits[0, far_cols[3:5]] = border_v
    hits[0, far_cols[5]] = other_v
    hits[0, near_cols[:4]] = other_v  # near band wins over where the hit lands
    assert hit_kind_counts(metric, hits)["left_arm"] == {"near": 4, "junction": 3, "border": 2, "other": 1}


def test_run_resumes_and_reports(tmp_path, demo_paths, capsys):
    clip, character = demo_paths
    out = tmp_path / "breakdown.jsonl"
    jobs = [("demo", character, clip)]
    first = run(jobs, ["copy"], out, fps=30.0, max_frames=8)
    rows = run(jobs, ["copy", "ik"], out, fps=30.0, max_frames=8)
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["method"] for r in lines] == ["copy", "ik"] and lines[0] == first[0]
    assert len(rows) == 2 and rows[0]["frames"] == 8
    assert run(jobs, ["copy"], out, fps=30.0, max_frames=6)[0]["frames"] == 6  # another protocol is measured anew
    report(rows, ["copy", "ik"])
    printed = capsys.readouterr().out
    assert "reachable" in printed and json.loads(printed.splitlines()[0])["pairs"] == {"copy": 1, "ik": 1}


def test_reachable_shares_read_the_kinds_from_strict_to_wide():
    counts = {("head", "junction"): 50, ("head", "other"): 5, ("left_arm", "near"): 20, ("left_arm", "junction"): 10,
              ("left_arm", "border"): 5, ("left_arm", "other"): 10}
    assert reachable_shares(counts) == {"other": 0.15, "other_border": 0.2, "limbs_far": 0.25, "far_but_head_junction": 0.3}
