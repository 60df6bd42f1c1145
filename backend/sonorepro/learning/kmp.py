"""Kernelized Movement Primitive (Huang et al., IJRR 2019; paper eqs. 9-14).

With reference points ``{s_n, mu_n, Sigma_n}`` (n = 1..N, outputs of dimension O) and the kernel
``k(a, b) = exp(-sigma_f ||a - b||^2)``, K is the (N O) x (N O) matrix of blocks ``k(s_i, s_j) I_O`` and

    mean(s*)       = k* (K + lam Sigma)^-1 mu
    covariance(s*) = (N / lam_c) (k(s*, s*) I_O - k* (K + lam_c Sigma)^-1 k*^T)

where ``k*`` is the O x (N O) row of blocks ``k(s*, s_n) I_O`` and ``Sigma`` the block diagonal of the ``Sigma_n``.
``lam_c`` sits inside the covariance inverse (Huang's formula; the paper's eq. 13 prints ``lam`` there by mistake).
Both systems are solved by Cholesky factors. ``alpha = (K + lam Sigma)^-1 mu`` is precomputed, so a mean query is a
kernel row times ``alpha``: one point costs N exponentials (``predict_mean_one``, the 500 Hz control path).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_solve, solve_triangular
from scipy.linalg.lapack import dpotrf

from sonorepro.learning._validation import as_2d, check_positive
from sonorepro.learning.errors import NotFittedError

FloatArray = NDArray[np.float64]

#: Default radius (input units) within which a new via/start/end point replaces the nearest reference point.
DEFAULT_REPLACE_TOL = 5e-4


#: Kernel values below this are set to 0. They change no sum in double precision, but left alone they, and their
#: products inside a Cholesky factorisation, become subnormal floats, which x86 FPUs handle ~100x slower: a
#: 3000 x 3000 factorisation (N = 1000, O = 3) took 1.2 s instead of 0.3 s. The error is < 1e-150 per entry, far
#: below the ``lam * Sigma`` regularisation, so the matrices stay positive definite.
KERNEL_FLOOR = 1e-150
_KERNEL_FLOOR_EXPONENT = float(-np.log(KERNEL_FLOOR))


def rbf_kernel(a: ArrayLike, b: ArrayLike, sigma_f: float) -> FloatArray:
    """``exp(-sigma_f ||a_i - b_j||^2)`` for inputs ``a`` (n, I) and ``b`` (m, I); returns shape (n, m).

    Values below ``KERNEL_FLOOR`` are returned as 0 (see there).
    """
    aa = np.asarray(a, dtype=float)
    bb = np.asarray(b, dtype=float)
    sq = (aa * aa).sum(axis=1)[:, None] + (bb * bb).sum(axis=1)[None, :] - 2.0 * aa @ bb.T
    exponent = sigma_f * np.maximum(sq, 0.0)
    return np.where(exponent < _KERNEL_FLOOR_EXPONENT, np.exp(-exponent), 0.0)


@numba.njit(cache=True)
def _mean_one(query: FloatArray, inputs: FloatArray, alpha: FloatArray, sigma_f: float, out: FloatArray) -> None:
    # One query, no temporaries: N exponentials and N x O multiply-adds into the caller's buffer.
    n, n_in = inputs.shape
    n_out = alpha.shape[1]
    for o in range(n_out):
        out[o] = 0.0
    for p in range(n):
        sq = 0.0
        for i in range(n_in):
            diff = query[i] - inputs[p, i]
            sq += diff * diff
        weight = np.exp(-sigma_f * sq)
        for o in range(n_out):
            out[o] += weight * alpha[p, o]


@numba.njit(cache=True)
def _chol_rank1_update(L: FloatArray, x: FloatArray) -> None:
    # In place: L L^T + x x^T = L' L'^T, O(n^2) (the classic cholupdate with Givens-like rotations).
    n = x.shape[0]
    for k in range(n):
        r = np.sqrt(L[k, k] * L[k, k] + x[k] * x[k])
        c = r / L[k, k]
        s = x[k] / L[k, k]
        L[k, k] = r
        for i in range(k + 1, n):
            L[i, k] = (L[i, k] + s * x[i]) / c
            x[i] = c * x[i] - s * L[i, k]


def _chol_delete_block(L: FloatArray, start: int, stop: int) -> FloatArray:
    """Cholesky factor of ``A`` with rows/columns ``start:stop`` removed, from the factor ``L`` of ``A``.

    The leading block is unchanged; the trailing block absorbs the removed columns by rank-1 updates, O(n^2) each.
    """
    trailing = np.ascontiguousarray(L[stop:, stop:])
    removed = L[stop:, start:stop]
    for col in range(removed.shape[1]):
        _chol_rank1_update(trailing, np.ascontiguousarray(removed[:, col]))
    n_new = L.shape[0] - (stop - start)
    out = np.zeros((n_new, n_new))
    out[:start, :start] = L[:start, :start]
    out[start:, :start] = L[stop:, :start]
    out[start:, start:] = trailing
    return out


def _chol_append(L: FloatArray, cross: FloatArray, corner: FloatArray) -> FloatArray:
    """Factor of ``[[A, cross], [cross^T, corner]]`` from the factor ``L`` of ``A``: one triangular solve, O(n^2 q)."""
    b = solve_triangular(L, cross, lower=True) if L.size else np.zeros((0, corner.shape[0]))
    schur = corner - b.T @ b
    n, q = L.shape[0], corner.shape[0]
    out = np.zeros((n + q, n + q))
    out[:n, :n] = L
    out[n:, :n] = b.T
    out[n:, n:] = np.linalg.cholesky(schur)
    return out


def _block_diag(covariances: FloatArray) -> FloatArray:
    """Block-diagonal matrix (N b, N b) of N blocks (b, b), point-major order."""
    n, b, _ = covariances.shape
    out = np.zeros((n * b, n * b))
    for i in range(b):
        for j in range(b):
            out[i::b, j::b][np.diag_indices(n)] = covariances[:, i, j]
    return out


def _factor(gram: FloatArray, blocks: FloatArray, reg: float) -> FloatArray:
    """Lower Cholesky factor (N b, N b) of ``kron(gram, I_b) + reg * blockdiag(blocks)``, ``blocks`` (N, b, b).

    Built in one buffer and factorised in place by LAPACK (which also zeroes the upper triangle): at N b = 3000
    the ``np.kron``, block-diagonal, sum, ``cho_factor`` and ``np.tril`` temporaries were five 72 MB copies.
    """
    n, b, _ = blocks.shape
    # Fortran order so LAPACK works on the buffer itself instead of a transposed copy.
    a = np.zeros((n * b, n * b), order="F")
    diagonal = np.arange(n) * b
    for i in range(b):
        a[i::b, i::b] = gram
        for j in range(b):
            a[diagonal + i, diagonal + j] += reg * blocks[:, i, j]
    factor, info = dpotrf(a, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(
            f"the KMP system is not positive definite (LAPACK dpotrf info {info}); check the reference covariances"
        )
    return np.asarray(factor)


def _output_groups(covariances: FloatArray) -> list[tuple[list[int], int]]:
    """How the outputs split into independent problems: a list of ``(outputs, block)``.

    K is ``k(s_i, s_j) I_O``, so outputs interact only through the reference covariances. Outputs that the
    covariances couple form one problem with blocks of size ``block = len(outputs)`` (matrix N block square).
    Uncoupled outputs are separate N x N problems, and those whose variances are equal at every reference point
    share one factorisation (``block = 1``, several right-hand sides). Same results as the full (N O) problem at
    1/O^2 to 1/O^3 of the cost.
    """
    o = covariances.shape[1]
    coupled = np.any(np.abs(covariances) > 0.0, axis=0)
    np.fill_diagonal(coupled, True)
    components: list[list[int]] = []
    seen: set[int] = set()
    for start in range(o):
        if start in seen:
            continue
        group, frontier = {start}, [start]
        while frontier:
            k = frontier.pop()
            for j in np.flatnonzero(coupled[k] | coupled[:, k]):
                if int(j) not in group:
                    group.add(int(j))
                    frontier.append(int(j))
        seen |= group
        components.append(sorted(group))
    groups: list[tuple[list[int], int]] = [(c, len(c)) for c in components if len(c) > 1]
    singles = [c[0] for c in components if len(c) == 1]
    while singles:
        first = singles.pop(0)
        same = [k for k in singles if np.array_equal(covariances[:, k, k], covariances[:, first, first])]
        singles = [k for k in singles if k not in same]
        groups.append(([first, *same], 1))
    return groups


class KMP:
    """Kernelized Movement Primitive regressor.

    Parameters
    ----------
    sigma_f : float
        Kernel precision in ``k(a, b) = exp(-sigma_f ||a - b||^2)`` (1 / input unit^2).
    lam : float
        Mean regularisation, multiplies the reference covariances inside the mean's inverse.
    lam_c : float
        Covariance regularisation, inside the covariance's inverse and in its ``N / lam_c`` scale.
    """

    def __init__(self, sigma_f: float = 1.0, lam: float = 1e-3, lam_c: float = 1.0) -> None:
        self.sigma_f = check_positive("sigma_f", sigma_f)
        self.lam = check_positive("lam", lam)
        self.lam_c = check_positive("lam_c", lam_c)

    # ----------------------------------------------------------------------------------------------- fitting
    def fit(self, inputs: ArrayLike, means: ArrayLike, covariances: ArrayLike) -> KMP:
        """Fit to reference points.

        Parameters
        ----------
        inputs : array_like, shape (N, I)
        means : array_like, shape (N, O)
        covariances : array_like, shape (N, O, O)
            Symmetric positive semi-definite.

        Returns
        -------
        self
        """
        s, mu, cov = self._check_points(inputs, means, covariances, n_inputs=None, n_outputs=None)
        self.inputs_, self.means_, self.covariances_ = s, mu, cov
        self._groups = _output_groups(cov)
        gram = rbf_kernel(s, s, self.sigma_f)
        self._factors_mean, self._factors_cov = [], []
        for group, block in self._groups:
            blocks = cov[:, group[:block]][:, :, group[:block]]
            self._factors_mean.append(_factor(gram, blocks, self.lam))
            # The two systems differ only in the regularisation: with lam == lam_c one factor serves both.
            same = self.lam == self.lam_c
            self._factors_cov.append(self._factors_mean[-1] if same else _factor(gram, blocks, self.lam_c))
        self._update_alpha()
        return self

    def add_points(
        self, inputs: ArrayLike, means: ArrayLike, covariances: ArrayLike, tol: float = DEFAULT_REPLACE_TOL
    ) -> KMP:
        """Add via, start or end points and refit.

        Each new point replaces the nearest reference point when that one is closer than ``tol`` (input units),
        else it is appended. The refit reuses the Cholesky factors: a replaced point is removed by rank-1 updates
        and the new points are appended as a block, O(N^2) instead of the O(N^3) of a refactorisation (new
        points whose covariances couple outputs the reference points did not couple force a full refit).

        Parameters
        ----------
        inputs : array_like, shape (q, I)
        means : array_like, shape (q, O)
        covariances : array_like, shape (q, O, O)
            Small covariances make the model pass through the point.
        tol : float
            Replacement radius in input units (default 5e-4, the paper's r).

        Returns
        -------
        self
        """
        self._check_fitted()
        n_in, n_out = self.inputs_.shape[1], self.means_.shape[1]
        s_new, mu_new, cov_new = self._check_points(inputs, means, covariances, n_inputs=n_in, n_outputs=n_out)
        sq = ((s_new[:, None, :] - self.inputs_[None, :, :]) ** 2).sum(axis=2)
        nearest = np.argmin(sq, axis=1)
        replaced = nearest[np.sqrt(sq[np.arange(len(nearest)), nearest]) < tol]
        if len(np.unique(replaced)) != len(replaced):
            raise ValueError(
                "two new points fall within tol of the same reference point; merge them or pass a smaller tol"
            )
        keep = np.setdiff1d(np.arange(self.inputs_.shape[0]), replaced)
        inputs_all = np.concatenate([self.inputs_[keep], s_new])
        means_all = np.concatenate([self.means_[keep], mu_new])
        covs_all = np.concatenate([self.covariances_[keep], cov_new])
        if _output_groups(covs_all) != self._groups:
            return self.fit(inputs_all, means_all, covs_all)
        cross_gram = rbf_kernel(self.inputs_[keep], s_new, self.sigma_f)
        new_gram = rbf_kernel(s_new, s_new, self.sigma_f)
        for g, (group, b) in enumerate(self._groups):
            cov_g = cov_new[:, group[:b]][:, :, group[:b]]
            for factors, reg in ((self._factors_mean, self.lam), (self._factors_cov, self.lam_c)):
                factor = factors[g]
                for r in np.sort(replaced)[::-1]:
                    factor = _chol_delete_block(factor, int(r) * b, int(r + 1) * b)
                cross = np.asarray(np.kron(cross_gram, np.eye(b)), dtype=float)
                corner = np.asarray(np.kron(new_gram, np.eye(b)) + reg * _block_diag(cov_g), dtype=float)
                factors[g] = _chol_append(factor, cross, corner)
        self.inputs_, self.means_, self.covariances_ = inputs_all, means_all, covs_all
        self._update_alpha()
        return self

    # -------------------------------------------------------------------------------------------- prediction
    def predict_mean(self, queries: ArrayLike) -> FloatArray:
        """Mean at ``queries`` shape (M, I); returns shape (M, O)."""
        self._check_fitted()
        q = as_2d("queries", queries, columns=self.inputs_.shape[1])
        return rbf_kernel(q, self.inputs_, self.sigma_f) @ self.alpha_

    def predict_mean_one(self, query: ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Mean at one query shape (I,), returned as shape (O,) (into ``out`` when given): the control hot path."""
        self._check_fitted()
        result = np.empty(self.alpha_.shape[1]) if out is None else out
        _mean_one(np.asarray(query, dtype=float), self.inputs_, self.alpha_, self.sigma_f, result)
        return result

    def predict(self, queries: ArrayLike, chunk: int = 256) -> tuple[FloatArray, FloatArray]:
        """Mean shape (M, O) and covariance shape (M, O, O) at ``queries`` shape (M, I).

        Queries are processed ``chunk`` at a time to bound memory at ``chunk * N * O^2`` floats.
        """
        self._check_fitted()
        q = as_2d("queries", queries, columns=self.inputs_.shape[1])
        n, o = self.means_.shape
        k_star = rbf_kernel(q, self.inputs_, self.sigma_f)  # (M, N)
        mean = k_star @ self.alpha_
        cov = np.zeros((q.shape[0], o, o))
        for (group, b), factor in zip(self._groups, self._factors_cov, strict=True):
            eye = np.eye(b)
            for start in range(0, q.shape[0], chunk):
                rows = k_star[start : start + chunk]  # (c, N)
                c = rows.shape[0]
                rhs = np.einsum("cn,op->nocp", rows, eye).reshape(n * b, c * b)
                w = solve_triangular(factor, rhs, lower=True, check_finite=False).reshape(n * b, c, b)
                block_cov = eye[None] - np.einsum("kco,kcp->cop", w, w)  # (c, b, b)
                if b == len(group):
                    g = np.asarray(group)
                    cov[start : start + c, g[:, None], g[None, :]] = block_cov
                else:  # outputs sharing one factor: the same variance for each
                    for k in group:
                        cov[start : start + c, k, k] = block_cov[:, 0, 0]
        return mean, (n / self.lam_c) * cov

    # --------------------------------------------------------------------------------------------- internals
    def _update_alpha(self) -> None:
        n, o = self.means_.shape
        alpha = np.zeros((n, o))
        for (group, b), factor in zip(self._groups, self._factors_mean, strict=True):
            if b == len(group):  # one coupled problem, point-major right-hand side
                rhs = self.means_[:, group].reshape(n * b)
                alpha[:, group] = cho_solve((factor, True), rhs).reshape(n, b)
            else:  # shared factor, one right-hand side per output
                alpha[:, group] = cho_solve((factor, True), self.means_[:, group])
        self.alpha_ = alpha

    def _check_fitted(self) -> None:
        if not hasattr(self, "alpha_"):
            raise NotFittedError("this KMP is not fitted yet; call fit(inputs, means, covariances) first")

    @staticmethod
    def _check_points(
        inputs: ArrayLike, means: ArrayLike, covariances: ArrayLike, *, n_inputs: int | None, n_outputs: int | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        s = np.asarray(inputs, dtype=float)
        s = as_2d("inputs", s, columns=n_inputs if n_inputs is not None else (s.shape[1] if s.ndim == 2 else 1))
        mu = np.asarray(means, dtype=float)
        mu = as_2d("means", mu, columns=n_outputs if n_outputs is not None else (mu.shape[1] if mu.ndim == 2 else 1))
        n, o = mu.shape
        if s.shape[0] != n:
            raise ValueError(f"expected as many inputs as means, got {s.shape[0]} inputs and {n} means")
        cov = np.asarray(covariances, dtype=float)
        if cov.shape != (n, o, o):
            raise ValueError(f"expected covariances of shape {(n, o, o)}, got {cov.shape}")
        if not np.all(np.isfinite(cov)):
            raise ValueError("covariances contain NaN or infinite values")
        if not np.allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-12):
            raise ValueError("covariances must be symmetric")
        if np.any(np.linalg.eigvalsh(cov) < -1e-12):
            raise ValueError("covariances must be positive semi-definite (found a negative eigenvalue)")
        return s, mu, cov
