"""The Pen breakdown by query group and band adds up to the metric's own count."""

import numpy as np

from evaluation.pen_breakdown import group_band_counts
from evaluation.penetration import PenetrationMetric
from test_metrics import body_with_arm, rest_frames


def test_group_band_counts_add_up_to_standard_pen(demo_target):
    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.12)
    metric = PenetrationMetric(ch, m, workers=1)
    pos, rot = rest_frames(ch.skeleton)
    result = metric.evaluate_world(pos, rot, keep_flags=True)
    counts = group_band_counts(metric, result.penetrating)
    assert counts[("left_arm", "far")] > 0
    total_query = metric.num_query[0]
    assert sum(counts.values()) / (pos.shape[0] * total_query) == result.pen
    arm = metric.groups["left_arm"]
    assert counts[("left_arm", "near")] == int(result.penetrating[:, arm.query[~arm.strict_query]].sum())
    assert set(np.unique([g for g, _ in counts])) == set(metric.groups)
