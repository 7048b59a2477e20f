"""E_pen's batched nearest neighbours: exact, as a float64 brute force, whatever float32 cannot tell apart."""

import numpy as np
import pytest

from refm_opt.energy import nearest
from refm_opt.energy.nearest import FramePoints


def _brute(points, query_slots, reference_slots):
    d = points[:, query_slots, None] - points[:, None, reference_slots]
    return np.argmin(np.einsum("fnmd,fnmd->fnm", d, d), axis=2)  # first of exact ties


@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_matches_float64_brute_force_far_from_the_origin(offset):
    rng = np.random.default_rng(3)
    points = rng.normal(size=(6, 400, 3)) * 0.4 + offset
    queries, references = np.arange(30), np.arange(50, 400)
    np.testing.assert_array_equal(FramePoints(points).nearest(queries, references),
                                  _brute(points, queries, references))


def test_near_ties_below_float32_resolution_and_exact_ties():
    rng = np.random.default_rng(4)
    points = rng.normal(size=(3, 60, 3))
    q, a, b, c = 0, 10, 11, 12
    direction = np.array([0.6, 0.0, 0.8])
    points[:, a] = points[:, q] + 0.001 * direction * (1 + 1e-9)  # farther by 1e-12 m: float32 sees a tie
    points[:, b] = points[:, q] - 0.001 * direction
    points[:, c] = points[:, b]  # an exact duplicate of b (a UV seam): the first one wins
    references = np.array([a, c, b] + list(range(20, 60)))
    got = FramePoints(points).nearest(np.array([q]), references)
    np.testing.assert_array_equal(got[:, 0], 1)  # c, the first of the exact tie {c, b}, not a
    np.testing.assert_array_equal(got, _brute(points, np.array([q]), references))


def test_frame_chunks_give_the_same_result(monkeypatch):
    rng = np.random.default_rng(5)
    points = rng.normal(size=(9, 120, 3))
    queries, references = np.arange(0, 120, 7), np.arange(3, 120, 2)
    whole = FramePoints(points).nearest(queries, references)
    monkeypatch.setattr(nearest, "CHUNK_ELEMENTS", len(queries) * len(references) * 2)  # two frames a chunk
    np.testing.assert_array_equal(FramePoints(points).nearest(queries, references), whole)
