"""KMP against scikit-learn's GaussianProcessRegressor (the independent oracle), far-field limits, via points."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF

from sonorepro.learning import KMP, NotFittedError, rbf_kernel


def _points(n=40, n_in=2, seed=0, s2=0.3):
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 1, (n, n_in))
    mu = np.c_[np.sin(5 * s[:, 0]), np.cos(3 * s[:, -1])]
    return s, mu, np.repeat(np.eye(2)[None] * s2, n, axis=0)


def _gp(s, mu, sigma_f, alpha):
    kernel = RBF(length_scale=1.0 / np.sqrt(2.0 * sigma_f))  # exp(-sigma_f d^2) = exp(-d^2 / (2 l^2))
    return GaussianProcessRegressor(kernel, alpha=alpha, optimizer=None, normalize_y=False).fit(s, mu)


def test_mean_and_covariance_equal_gp_posterior() -> None:
    s, mu, cov = _points()
    s2, sigma_f, lam, lam_c = 0.3, 4.0, 0.5, 2.0
    kmp = KMP(sigma_f, lam, lam_c).fit(s, mu, cov)
    queries = np.random.default_rng(9).uniform(-0.2, 1.2, (15, 2))
    mean, covariance = kmp.predict(queries)
    np.testing.assert_allclose(mean, _gp(s, mu, sigma_f, lam * s2).predict(queries), atol=1e-10)
    _, gp_cov = _gp(s, mu, sigma_f, lam_c * s2).predict(queries, return_cov=True)
    n = s.shape[0]
    for o in range(2):
        np.testing.assert_allclose(covariance[:, o, o], n / lam_c * np.diag(gp_cov[:, :, o]), atol=1e-10)
    np.testing.assert_allclose(covariance[:, 0, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(kmp.predict_mean(queries), mean, atol=1e-12)
    for q, m in zip(queries, mean, strict=True):
        np.testing.assert_allclose(kmp.predict_mean_one(q), m, atol=1e-12)


def test_far_field_limits() -> None:
    s, mu, cov = _points()
    kmp = KMP(10.0, 1e-2, 5.0).fit(s, mu, cov)
    mean, covariance = kmp.predict(np.array([[50.0, -50.0]]))
    np.testing.assert_allclose(mean, 0.0, atol=1e-12)
    np.testing.assert_allclose(covariance[0], s.shape[0] / 5.0 * np.eye(2), atol=1e-12)


def test_lam_c_sits_inside_the_covariance_inverse() -> None:
    # With one reference point at the query, Huang's formula gives (N / lam_c) (1 - 1 / (1 + lam_c s2)).
    kmp = KMP(1.0, 1e-3, 4.0).fit(np.zeros((1, 1)), np.ones((1, 1)), np.full((1, 1, 1), 0.5))
    _, covariance = kmp.predict(np.zeros((1, 1)))
    assert covariance[0, 0, 0] == pytest.approx((1.0 / 4.0) * (1.0 - 1.0 / (1.0 + 4.0 * 0.5)), abs=1e-12)


def test_add_points_equals_a_full_refit() -> None:
    s, mu, cov = _points()
    rng = np.random.default_rng(1)
    new_s = np.r_[s[[3]] + 1e-4, [[2.0, 2.0]], s[[10]] - 2e-4]  # replace point 3, append one, replace point 10
    new_mu, new_cov = rng.normal(size=(3, 2)), np.repeat(np.eye(2)[None] * 1e-5, 3, axis=0)
    updated = KMP(4.0, 0.5, 2.0).fit(s, mu, cov).add_points(new_s, new_mu, new_cov)
    keep = np.setdiff1d(np.arange(s.shape[0]), [3, 10])
    full = KMP(4.0, 0.5, 2.0).fit(np.r_[s[keep], new_s], np.r_[mu[keep], new_mu], np.r_[cov[keep], new_cov])
    assert updated.inputs_.shape == (41, 2)
    queries = rng.uniform(0, 1, (20, 2))
    for a, b in zip(updated.predict(queries), full.predict(queries), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-8)
    np.testing.assert_allclose(updated.alpha_, full.alpha_, atol=1e-8)


def test_via_points_are_hit() -> None:
    s = np.linspace(0, 1, 60)[:, None]
    kmp = KMP(200.0, 1e-2, 1.0).fit(s, np.sin(6 * s), np.full((60, 1, 1), 0.1))
    via = np.array([[0.5], [0.0]])
    kmp.add_points(via, np.array([[3.0], [-1.0]]), np.full((2, 1, 1), 1e-6))
    np.testing.assert_allclose(kmp.predict_mean(via)[:, 0], [3.0, -1.0], atol=1e-2)


def test_errors_say_what_is_wrong() -> None:
    s, mu, cov = _points()
    with pytest.raises(NotFittedError, match="fit"):
        KMP().predict_mean(s)
    with pytest.raises(ValueError, match=r"covariances of shape \(40, 2, 2\)"):
        KMP().fit(s, mu, cov[:, 0])
    with pytest.raises(ValueError, match="as many inputs as means"):
        KMP().fit(s[:-1], mu, cov)
    with pytest.raises(ValueError, match="symmetric"):
        KMP().fit(s, mu, cov + np.array([[0, 1e-3], [0, 0]]))
    with pytest.raises(ValueError, match="sigma_f"):
        KMP(sigma_f=-1.0)
    kmp = KMP().fit(s, mu, cov)
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        kmp.predict(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="same reference point"):
        kmp.add_points(s[[0, 0]] + 1e-5, mu[[0, 0]], cov[[0, 0]])


def _dense_kmp(s, mu, cov, sigma_f, lam, lam_c, queries):
    """The DESIGN.md formulas written out densely with explicit solves (an independent reading of them)."""
    n, o = mu.shape
    big_k = np.kron(np.exp(-sigma_f * ((s[:, None] - s[None]) ** 2).sum(-1)), np.eye(o))
    sigma = np.zeros((n * o, n * o))
    for i in range(n):
        sigma[i * o : (i + 1) * o, i * o : (i + 1) * o] = cov[i]
    means, covs = [], []
    for q in queries:
        k_star = np.kron(np.exp(-sigma_f * ((s - q) ** 2).sum(-1))[None], np.eye(o))  # (O, N O)
        means.append(k_star @ np.linalg.solve(big_k + lam * sigma, mu.reshape(-1)))
        covs.append(n / lam_c * (np.eye(o) - k_star @ np.linalg.solve(big_k + lam_c * sigma, k_star.T)))
    return np.array(means), np.array(covs)


def test_coupled_outputs_follow_the_dense_formula() -> None:
    rng = np.random.default_rng(4)
    s, mu, _ = _points(n=25)
    a = rng.normal(size=(25, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) * 0.1 + 1e-3 * np.eye(2)  # full covariances couple the two outputs
    queries = rng.uniform(0, 1, (7, 2))
    kmp = KMP(3.0, 0.2, 3.0).fit(s, mu, cov)
    for got, want in zip(kmp.predict(queries), _dense_kmp(s, mu, cov, 3.0, 0.2, 3.0, queries), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    # Incremental via points on the coupled problem equal the dense formula on the updated set too.
    new_s, new_mu = np.r_[s[[5]] + 1e-5, [[0.5, 0.5]]], rng.normal(size=(2, 2))
    new_cov = np.repeat((np.eye(2) + 0.5)[None] * 1e-3, 2, axis=0)
    kmp.add_points(new_s, new_mu, new_cov)
    keep = np.setdiff1d(np.arange(25), [5])
    want = _dense_kmp(np.r_[s[keep], new_s], np.r_[mu[keep], new_mu], np.r_[cov[keep], new_cov], 3.0, 0.2, 3.0, queries)
    for got, expected in zip(kmp.predict(queries), want, strict=True):
        np.testing.assert_allclose(got, expected, atol=1e-8)


def test_equal_regularisations_share_one_factor_and_match_the_dense_formula() -> None:
    rng = np.random.default_rng(5)
    s, mu, _ = _points(n=20)
    a = rng.normal(size=(20, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) * 0.1 + 1e-3 * np.eye(2)
    queries = rng.uniform(0, 1, (5, 2))
    kmp = KMP(3.0, 0.5, 0.5).fit(s, mu, cov)
    for got, want in zip(kmp.predict(queries), _dense_kmp(s, mu, cov, 3.0, 0.5, 0.5, queries), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_kernel_has_no_subnormal_values() -> None:
    from sonorepro.learning.kmp import KERNEL_FLOOR

    s = np.linspace(0.0, 1.0, 400)[:, None]
    gram = rbf_kernel(s, s, 2000.0)  # exp(-2000 d^2) spans every magnitude down to underflow
    exact = np.exp(-2000.0 * (s - s.T) ** 2)
    assert not np.any((gram > 0.0) & (gram < np.finfo(float).tiny))
    kept = exact >= 10 * KERNEL_FLOOR  # clear of the floor, where rounding of the distance may move an entry
    np.testing.assert_allclose(gram[kept], exact[kept], rtol=1e-9)
    assert np.all(gram[exact < 0.1 * KERNEL_FLOOR] == 0.0)
