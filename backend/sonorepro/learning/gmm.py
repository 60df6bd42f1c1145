"""Gaussian mixture by EM (scikit-learn) and Gaussian mixture regression (paper eqs. 1-6), vectorised over queries."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from sonorepro.learning._validation import as_2d

FloatArray = NDArray[np.float64]

#: The paper's code regularises the EM covariances by 1e-6 on the diagonal.
DEFAULT_REG_COVAR = 1e-6


@dataclass(frozen=True)
class GaussianMixtureParams:
    """A fitted mixture: ``weights`` (K,), ``means`` (K, D), ``covariances`` (K, D, D)."""

    weights: FloatArray
    means: FloatArray
    covariances: FloatArray

    @property
    def n_components(self) -> int:
        """Number of components K."""
        return int(self.weights.shape[0])


def fit_gmm(
    data: ArrayLike,
    n_components: int | None = None,
    *,
    reg_covar: float = DEFAULT_REG_COVAR,
    random_state: int = 0,
    candidates: Sequence[int] = tuple(range(1, 13)),
    init: GaussianMixtureParams | None = None,
    max_iter: int = 100,
) -> GaussianMixtureParams:
    """Fit a full-covariance Gaussian mixture by EM on joint ``[inputs, outputs]`` samples.

    Parameters
    ----------
    data : array_like, shape (n_samples, n_dims)
    n_components : int, optional
        Number of components; when None, the member of ``candidates`` with the lowest BIC.
    reg_covar : float
        Added to the covariance diagonals (the paper's 1e-6).
    random_state : int
        Seed of the k-means initialisation.
    candidates : sequence of int
        Component counts tried by BIC when ``n_components`` is None (capped at the number of samples).
    init : GaussianMixtureParams, optional
        Start EM from this mixture instead of k-means (a warm start: cross-validation folds start from the fit on
        all data and need few iterations); fixes the number of components.
    max_iter : int
        EM iteration limit.

    Returns
    -------
    GaussianMixtureParams
    """
    # scikit-learn is heavy to import; only the fit needs it.
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    x = as_2d("data", data, min_rows=2)
    # EM on a few dimensions is hundreds of tiny LAPACK calls per iteration; a multi-threaded BLAS spends far
    # longer waking its threads than computing (measured 30x slower on the 2-core build machine under load).
    with threadpool_limits(limits=1):
        return _fit(x, n_components, reg_covar, random_state, candidates, init, max_iter)


def _fit(
    x: FloatArray,
    n_components: int | None,
    reg_covar: float,
    random_state: int,
    candidates: Sequence[int],
    init: GaussianMixtureParams | None,
    max_iter: int,
) -> GaussianMixtureParams:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    if init is not None:
        if init.means.shape[1] != x.shape[1]:
            raise ValueError(f"init has {init.means.shape[1]} dimensions, data has {x.shape[1]}")
        warm = GaussianMixture(
            init.n_components,
            covariance_type="full",
            reg_covar=reg_covar,
            random_state=random_state,
            max_iter=max_iter,
            weights_init=init.weights,
            means_init=init.means,
            precisions_init=np.linalg.inv(init.covariances),
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # a warm start stopped early is still a fit
            warm.fit(x)
        return GaussianMixtureParams(
            np.asarray(warm.weights_, dtype=float),
            np.asarray(warm.means_, dtype=float),
            np.asarray(warm.covariances_, dtype=float),
        )
    if n_components is not None:
        if n_components < 1 or n_components > x.shape[0]:
            raise ValueError(
                f"n_components must be between 1 and the number of samples {x.shape[0]}, got {n_components}"
            )
        counts = [int(n_components)]
    else:
        counts = sorted({int(c) for c in candidates if 1 <= int(c) <= x.shape[0]})
        if not counts:
            raise ValueError(f"no usable component count among candidates {list(candidates)} for {x.shape[0]} samples")
    best: GaussianMixture | None = None
    best_bic = np.inf
    for count in counts:
        model = GaussianMixture(
            count, covariance_type="full", reg_covar=reg_covar, random_state=random_state, max_iter=max_iter
        )
        model.fit(x)
        bic = model.bic(x) if len(counts) > 1 else 0.0
        if bic < best_bic:
            best, best_bic = model, bic
    assert best is not None
    return GaussianMixtureParams(
        weights=np.asarray(best.weights_, dtype=float),
        means=np.asarray(best.means_, dtype=float),
        covariances=np.asarray(best.covariances_, dtype=float),
    )


def gmr(
    weights: ArrayLike,
    means: ArrayLike,
    covariances: ArrayLike,
    inputs: ArrayLike,
    input_dims: Sequence[int] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Gaussian mixture regression: the conditional of the outputs given the inputs, collapsed to one Gaussian.

    Parameters
    ----------
    weights : array_like, shape (K,)
    means : array_like, shape (K, D)
    covariances : array_like, shape (K, D, D)
    inputs : array_like, shape (M, I) or (M,) for I = 1
        Query values of the input dimensions.
    input_dims : sequence of int, optional
        Which of the D dimensions are inputs; default the first I (inputs first, as the paper's eqs. 3-6).

    Returns
    -------
    means : ndarray, shape (M, O)
        ``sum_k h_k(x) mu_k(x)`` with ``O = D - I``.
    covariances : ndarray, shape (M, O, O)
        ``sum_k h_k(x) (Sigma_k + mu_k(x) mu_k(x)^T) - mu(x) mu(x)^T``.
    """
    w = np.asarray(weights, dtype=float)
    mu = np.asarray(means, dtype=float)
    cov = np.asarray(covariances, dtype=float)
    if w.ndim != 1 or mu.ndim != 2 or mu.shape[0] != w.shape[0]:
        raise ValueError(f"expected weights (K,) and means (K, D), got {w.shape} and {mu.shape}")
    k, d = mu.shape
    if cov.shape != (k, d, d):
        raise ValueError(f"expected covariances of shape {(k, d, d)}, got {cov.shape}")
    x = np.asarray(inputs, dtype=float)
    n_in = x.shape[1] if x.ndim == 2 else 1
    x = as_2d("inputs", x, columns=n_in)
    idx_in = np.arange(n_in) if input_dims is None else np.asarray(input_dims, dtype=int)
    if idx_in.shape != (n_in,) or len(set(idx_in.tolist())) != n_in or np.any((idx_in < 0) | (idx_in >= d)):
        raise ValueError(f"input_dims must name {n_in} distinct dimensions in [0, {d}), got {list(idx_in)}")
    idx_out = np.setdiff1d(np.arange(d), idx_in)
    if idx_out.size == 0:
        raise ValueError("every dimension is an input; GMR needs at least one output dimension")

    mu_i, mu_o = mu[:, idx_in], mu[:, idx_out]
    s_ii = cov[:, idx_in][:, :, idx_in]
    s_oi = cov[:, idx_out][:, :, idx_in]
    s_oo = cov[:, idx_out][:, :, idx_out]
    chol = np.linalg.cholesky(s_ii)  # (K, I, I)
    # Regression matrices A_k = S_oi S_ii^-1 (eq. 4) and conditional covariances S_oo - A_k S_io (eq. 5).
    regress = np.linalg.solve(s_ii, np.swapaxes(s_oi, 1, 2)).swapaxes(1, 2)  # (K, O, I)
    cond_cov = s_oo - regress @ np.swapaxes(s_oi, 1, 2)  # (K, O, O)

    diff = x[:, None, :] - mu_i[None, :, :]  # (M, K, I)
    cond_mean = mu_o[None] + np.einsum("koi,mki->mko", regress, diff)  # (M, K, O)
    # Responsibilities h_k(x) (eq. 3) from the marginal Gaussians of the inputs, in log space for stability.
    z = np.linalg.solve(chol[None], diff[..., None])[..., 0]  # (M, K, I)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)  # (K,)
    log_pdf = -0.5 * (np.einsum("mki,mki->mk", z, z) + log_det[None] + n_in * np.log(2.0 * np.pi))
    with np.errstate(divide="ignore"):
        log_h = np.log(w)[None] + log_pdf
    h = np.exp(log_h - logsumexp(log_h, axis=1, keepdims=True))  # (M, K)

    mean = np.einsum("mk,mko->mo", h, cond_mean)
    second = np.einsum("mk,koq->moq", h, cond_cov) + np.einsum("mk,mko,mkq->moq", h, cond_mean, cond_mean)
    return mean, second - np.einsum("mo,mq->moq", mean, mean)
