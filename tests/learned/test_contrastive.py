"""The supervised contrastive loss against a hand-computed batch, and the held-out statistics."""

import math

import numpy as np
import pytest
import torch

from learned.contrastive import supervised_contrastive_loss
from learned.heldout import embedding_statistics


def _by_hand(z, labels, tau, positives="inside"):
    """The loss written out with loops (self in the denominator): the report's, with the positives averaged
    inside the log, or L_out, the mean over positives of -log(exp(s_ip) / sum_a exp(s_ia))."""
    n = len(z)
    dot = lambda a, b: sum(x * y for x, y in zip(a, b))
    losses = []
    for i in range(n):
        pos = [p for p in range(n) if p != i and labels[p] == labels[i]]
        if not pos:
            continue
        denominator = sum(math.exp(dot(z[i], z[a]) / tau) for a in range(n))
        shares = [math.exp(dot(z[i], z[p]) / tau) / denominator for p in pos]
        losses.append(-math.log(sum(shares) / len(pos)) if positives == "inside"
                      else sum(-math.log(x) for x in shares) / len(pos))
    return sum(losses) / len(losses)


def test_loss_matches_hand_computation():
    s = 1 / math.sqrt(2)
    z = [(1.0, 0.0), (s, s), (0.0, 1.0), (-1.0, 0.0), (0.6, 0.8)]
    labels = [0, 0, 1, 1, 2]  # the last anchor has no positive: left out of the mean
    for tau in (0.1, 0.5):
        got = supervised_contrastive_loss(torch.tensor(z, dtype=torch.float64), torch.tensor(labels), tau)
        assert float(got) == pytest.approx(_by_hand(z, labels, tau), rel=1e-12)


def test_positives_outside_the_log_match_hand_computation_and_differ_from_inside():
    s = 1 / math.sqrt(2)
    z = [(1.0, 0.0), (s, s), (0.0, 1.0), (-1.0, 0.0), (0.6, 0.8)]
    labels = [0, 0, 0, 1, 1]  # three positives for the first anchors: the two averages differ
    zt, yt = torch.tensor(z, dtype=torch.float64), torch.tensor(labels)
    outside = float(supervised_contrastive_loss(zt, yt, 0.1, positives="outside"))
    assert outside == pytest.approx(_by_hand(z, labels, 0.1, "outside"), rel=1e-12)
    assert outside > float(supervised_contrastive_loss(zt, yt, 0.1)) + 0.1  # Jensen: the mean of -log >= -log of the mean
    with pytest.raises(ValueError, match="positives must be one of"):
        supervised_contrastive_loss(zt, yt, 0.1, positives="both")


def test_loss_falls_as_positives_gather():
    labels = torch.tensor([0, 0, 1, 1])
    apart = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    together = torch.tensor([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    assert supervised_contrastive_loss(together, labels) < supervised_contrastive_loss(apart, labels)


def test_loss_needs_a_positive():
    with pytest.raises(ValueError, match="positive"):
        supervised_contrastive_loss(torch.eye(3), torch.tensor([0, 1, 2]))


def test_embedding_statistics_of_constructed_classes():
    z = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 1.0, 0]])
    stats = embedding_statistics(z, identity=np.array([0, 0, 1, 1]), character=np.array([0, 1, 0, 1]))
    assert stats["positive_cos"] == pytest.approx(1.0)
    assert stats["negative_cos"] == pytest.approx(0.0)
    assert stats["negative_cos_same_character"] == pytest.approx(0.0)
    assert stats["intra_distance"] == pytest.approx(0.0, abs=1e-12)
    assert stats["inter_distance"] == pytest.approx(math.sqrt(2))
    assert stats["separation_ratio"] == pytest.approx(1.0)
