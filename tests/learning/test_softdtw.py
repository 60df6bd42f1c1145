"""Soft-DTW against tslearn (the independent oracle), expected alignment, warping path, medoid, set alignment."""

from __future__ import annotations

import numpy as np
import pytest
from tslearn.metrics import dtw_path
from tslearn.metrics import soft_dtw as tslearn_soft_dtw
from tslearn.metrics import soft_dtw_alignment as tslearn_alignment

from sonorepro.learning import (
    align_set,
    align_to_reference,
    medoid_index,
    pairwise_soft_dtw,
    soft_dtw,
    soft_dtw_alignment,
    warping_path,
)


@pytest.mark.parametrize(
    ("n", "m", "d", "gamma"), [(1, 1, 1, 1.0), (7, 11, 1, 0.01), (60, 45, 3, 2.5), (200, 230, 2, 0.1)]
)
def test_value_equals_tslearn(n: int, m: int, d: int, gamma: float) -> None:
    rng = np.random.default_rng(n * 100 + m)
    x, y = rng.normal(size=(n, d)), rng.normal(size=(m, d)) * 2.0
    assert soft_dtw(x, y, gamma) == pytest.approx(tslearn_soft_dtw(x, y, gamma), abs=1e-8)


def test_univariate_input_is_one_feature() -> None:
    x, y = np.array([1.0, 2.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0, 4.0])
    assert soft_dtw(x, y, 1.0) == pytest.approx(tslearn_soft_dtw(x, y, 1.0), abs=1e-12)


def test_alignment_equals_tslearn() -> None:
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(30, 2)), rng.normal(size=(25, 2))
    value, alignment = soft_dtw_alignment(x, y, 0.5)
    expected_alignment, expected_value = tslearn_alignment(x, y, 0.5)
    assert value == pytest.approx(expected_value, abs=1e-8)
    np.testing.assert_allclose(alignment, expected_alignment, atol=1e-8)
    assert np.all(alignment >= -1e-12)
    assert np.all(alignment <= 1.0 + 1e-9)


def test_warping_path_is_monotone_and_hard_limit_matches_dtw() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(40, 1)).cumsum(0), rng.normal(size=(33, 1)).cumsum(0)
    _, alignment = soft_dtw_alignment(x, y, 1e-3)
    path = warping_path(alignment)
    steps = np.diff(path, axis=0)
    assert tuple(path[0]) == (0, 0)
    assert tuple(path[-1]) == (39, 32)
    assert set(map(tuple, steps)) <= {(0, 1), (1, 0), (1, 1)}
    # At small gamma the expected alignment concentrates on the DTW optimum: the path is tslearn's DTW path.
    expected, _ = dtw_path(x, y)
    assert [tuple(p) for p in path] == [tuple(p) for p in expected]


def test_warping_path_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match="alignment matrix"):
        warping_path(np.zeros(3))


def test_medoid_is_the_central_sequence() -> None:
    base = np.sin(np.linspace(0, 6, 80))[:, None]
    seqs = [base * a for a in (0.6, 0.9, 1.0, 1.1, 1.6)]
    dist = pairwise_soft_dtw(seqs, 0.1)
    np.testing.assert_allclose(dist, dist.T)
    assert medoid_index(dist) == 2
    assert medoid_index(dist, among=[0, 1, 4]) == 1


def test_align_to_reference_recovers_a_known_warp() -> None:
    t = np.linspace(0.0, 1.0, 200)
    reference = np.c_[np.sin(2 * np.pi * 2 * t), t]
    warp = t**1.5  # the demonstration runs slow first, then fast
    demo_t = np.linspace(0.0, 1.0, 200)
    demo = np.c_[np.sin(2 * np.pi * 2 * np.interp(demo_t, warp, t)), np.interp(demo_t, warp, t)]
    idx = align_to_reference(demo, reference, 0.01)
    assert np.all(np.diff(idx) >= 0)
    # Reference sample j (time t_j) shows up in the demonstration at warp(t_j).
    np.testing.assert_allclose(idx / 199.0, warp, atol=0.02)


def test_mismatched_features_are_rejected() -> None:
    with pytest.raises(ValueError, match="same number of features"):
        soft_dtw(np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="gamma"):
        soft_dtw(np.zeros((3, 2)), np.zeros((3, 2)), gamma=0.0)


def test_align_set_uses_the_medoid_and_recovers_shifts() -> None:
    t = np.linspace(0.0, 1.0, 120)
    seqs = [np.c_[np.exp(-(((t - centre) / 0.08) ** 2)), t] for centre in (0.40, 0.45, 0.50, 0.55, 0.62)]
    ref, positions = align_set(seqs, 0.01)
    assert ref == 2
    np.testing.assert_array_equal(positions[ref], np.arange(120))
    # The bump peak of each sequence lands on the reference's peak.
    peak_ref = int(np.argmax(seqs[ref][:, 0]))
    for seq, pos in zip(seqs, positions, strict=True):
        assert abs(pos[peak_ref] - np.argmax(seq[:, 0])) <= 2
