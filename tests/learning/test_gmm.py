"""GMM by EM and GMR against the gmr package (the independent oracle)."""

from __future__ import annotations

import numpy as np
import pytest
from gmr import GMM

from sonorepro.learning import fit_gmm, gmr


@pytest.fixture(scope="module")
def mixture():
    rng = np.random.default_rng(0)
    x = rng.uniform(-2, 2, 600)
    data = np.c_[x, rng.normal(0, 0.3, 600), np.sin(2 * x) + rng.normal(0, 0.1, 600), x**2 + rng.normal(0, 0.2, 600)]
    return fit_gmm(data, 6, random_state=0)


@pytest.mark.parametrize("input_dims", [None, [1, 3], [2]])
def test_gmr_equals_gmr_package(mixture, input_dims) -> None:
    rng = np.random.default_rng(1)
    n_in = 2 if input_dims is None else len(input_dims)
    queries = rng.normal(size=(25, n_in))
    mean, cov = gmr(mixture.weights, mixture.means, mixture.covariances, queries, input_dims)
    oracle = GMM(mixture.n_components, priors=mixture.weights, means=mixture.means, covariances=mixture.covariances)
    indices = [0, 1] if input_dims is None else input_dims
    for i, q in enumerate(queries):
        mvn = oracle.condition(indices, q).to_mvn()
        np.testing.assert_allclose(mean[i], mvn.mean, atol=1e-10, rtol=0)
        np.testing.assert_allclose(cov[i], mvn.covariance, atol=1e-10, rtol=0)


def test_gmr_far_from_every_component_stays_finite(mixture) -> None:
    mean, cov = gmr(mixture.weights, mixture.means, mixture.covariances, np.array([[1e3, -1e3]]))
    assert np.all(np.isfinite(mean))
    assert np.all(np.isfinite(cov))


def test_bic_finds_the_number_of_clusters() -> None:
    rng = np.random.default_rng(4)
    centres = np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    data = np.concatenate([c + rng.normal(0, 0.5, (200, 2)) for c in centres])
    assert fit_gmm(data, random_state=0, candidates=range(1, 7)).n_components == 3


def test_fit_is_reproducible_and_regularised() -> None:
    data = np.random.default_rng(5).normal(size=(300, 3))
    a, b = fit_gmm(data, 4, random_state=3), fit_gmm(data, 4, random_state=3)
    np.testing.assert_array_equal(a.means, b.means)
    # Degenerate data (a constant column) still gives positive-definite covariances thanks to reg_covar.
    flat = np.c_[data[:, :2], np.zeros(300)]
    assert np.all(np.linalg.eigvalsh(fit_gmm(flat, 2).covariances) > 0)


def test_warm_start_keeps_the_component_count() -> None:
    data = np.random.default_rng(6).normal(size=(300, 2))
    start = fit_gmm(data, 5)
    assert fit_gmm(data[:200], init=start, max_iter=5).n_components == 5


def test_bad_shapes_are_rejected(mixture) -> None:
    with pytest.raises(ValueError, match="covariances of shape"):
        gmr(mixture.weights, mixture.means, mixture.covariances[:, :2, :2], np.zeros((1, 2)))
    with pytest.raises(ValueError, match="input_dims"):
        gmr(mixture.weights, mixture.means, mixture.covariances, np.zeros((1, 2)), [0, 0])
    with pytest.raises(ValueError, match="n_components"):
        fit_gmm(np.zeros((5, 2)), 9)
    with pytest.raises(ValueError, match="NaN"):
        fit_gmm(np.full((5, 2), np.nan), 1)
