"""Soft-DTW (Cuturi and Blondel, ICML 2017) with squared Euclidean cost, its expected alignment, a monotone warping
path, the medoid of a set by Soft-DTW distance, and the alignment of a set of sequences to a reference.

The recursions are compiled with numba (``cache=True``): each cell depends on three neighbours, so a compiled
double loop with the cost computed in place beats both a Python loop and a numpy anti-diagonal sweep at n = 1000
(``benchmarks/learning.py`` measures it beside tslearn).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.learning._validation import as_2d, check_positive

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


# Finite-value fast-math only (no nnan/ninf): the boundary cells hold the largest float, never inf or NaN.
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _softmin3(a: float, b: float, c: float, gamma: float, inv_gamma: float) -> float:
    # -gamma * log(sum exp(-v / gamma)) with the smallest value factored out so exp() never overflows.
    lo = min(min(a, b), c)
    return lo - gamma * np.log(
        np.exp((lo - a) * inv_gamma) + np.exp((lo - b) * inv_gamma) + np.exp((lo - c) * inv_gamma)
    )


@numba.njit(cache=True, fastmath=_FAST)
def _forward(x: FloatArray, y: FloatArray, gamma: float) -> FloatArray:
    # R is padded by one boundary row/column before (largest float) and one after (used by the backward pass).
    n, m, d = x.shape[0], y.shape[0], x.shape[1]
    big = np.finfo(np.float64).max
    inv_gamma = 1.0 / gamma
    R = np.empty((n + 2, m + 2))
    R[:, 0] = big
    R[0, :] = big
    R[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost = 0.0
            for k in range(d):
                diff = x[i - 1, k] - y[j - 1, k]
                cost += diff * diff
            R[i, j] = cost + _softmin3(R[i - 1, j], R[i - 1, j - 1], R[i, j - 1], gamma, inv_gamma)
    return R


@numba.njit(cache=True)
def _backward(x: FloatArray, y: FloatArray, R: FloatArray, gamma: float) -> FloatArray:
    # Algorithm 2 of Cuturi and Blondel: E[i, j] = d value / d cost[i, j], the expected alignment matrix.
    n, m, d = x.shape[0], y.shape[0], x.shape[1]
    D = np.zeros((n + 1, m + 1))
    for i in range(n):
        for j in range(m):
            cost = 0.0
            for k in range(d):
                diff = x[i, k] - y[j, k]
                cost += diff * diff
            D[i, j] = cost
    R = R.copy()
    R[:, m + 1] = -np.inf
    R[n + 1, :] = -np.inf
    R[n + 1, m + 1] = R[n, m]
    E = np.zeros((n + 2, m + 2))
    E[n + 1, m + 1] = 1.0
    for j in range(m, 0, -1):
        for i in range(n, 0, -1):
            a = np.exp((R[i + 1, j] - R[i, j] - D[i, j - 1]) / gamma)
            b = np.exp((R[i, j + 1] - R[i, j] - D[i - 1, j]) / gamma)
            c = np.exp((R[i + 1, j + 1] - R[i, j] - D[i, j]) / gamma)
            E[i, j] = E[i + 1, j] * a + E[i, j + 1] * b + E[i + 1, j + 1] * c
    return E[1 : n + 1, 1 : m + 1]


@numba.njit(cache=True)
def _max_path(weights: FloatArray) -> IntArray:
    # Monotone path from (0, 0) to (n-1, m-1) with steps (1,0), (0,1), (1,1) maximising the summed weights.
    n, m = weights.shape
    P = np.full((n, m), -np.inf)
    P[0, 0] = weights[0, 0]
    for i in range(n):
        for j in range(m):
            if i == 0 and j == 0:
                continue
            best = -np.inf
            if i > 0 and j > 0:
                best = P[i - 1, j - 1]
            if i > 0 and P[i - 1, j] > best:
                best = P[i - 1, j]
            if j > 0 and P[i, j - 1] > best:
                best = P[i, j - 1]
            P[i, j] = weights[i, j] + best
    path = np.empty((n + m, 2), dtype=np.int64)
    i, j, k = n - 1, m - 1, 0
    while True:
        path[k, 0] = i
        path[k, 1] = j
        k += 1
        if i == 0 and j == 0:
            break
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            diag, up, left = P[i - 1, j - 1], P[i - 1, j], P[i, j - 1]
            if diag >= up and diag >= left:
                i -= 1
                j -= 1
            elif up >= left:
                i -= 1
            else:
                j -= 1
    return path[:k][::-1].copy()


def _pair(x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
    xa = np.ascontiguousarray(as_2d("x", x))
    ya = np.ascontiguousarray(as_2d("y", y))
    if xa.shape[1] != ya.shape[1]:
        raise ValueError(f"x and y need the same number of features, got {xa.shape[1]} and {ya.shape[1]}")
    return xa, ya


def soft_dtw(x: ArrayLike, y: ArrayLike, gamma: float = 1.0) -> float:
    """Soft-DTW value between two sequences with squared Euclidean cost.

    Parameters
    ----------
    x : array_like, shape (n,) or (n, d)
    y : array_like, shape (m,) or (m, d)
    gamma : float
        Smoothing (> 0); the paper's code uses 2.5.

    Returns
    -------
    float
        ``min^gamma`` over alignments of the summed squared distances (equals ``tslearn.metrics.soft_dtw``).
    """
    xa, ya = _pair(x, y)
    R = _forward(xa, ya, check_positive("gamma", gamma))
    return float(R[xa.shape[0], ya.shape[0]])


def soft_dtw_alignment(x: ArrayLike, y: ArrayLike, gamma: float = 1.0) -> tuple[float, FloatArray]:
    """Soft-DTW value and expected alignment matrix (the gradient of the value with respect to the cost matrix).

    Returns
    -------
    value : float
    alignment : ndarray, shape (n, m)
        Entries in [0, 1]; ``alignment[i, j]`` is the soft probability that ``x[i]`` is matched to ``y[j]``.
    """
    xa, ya = _pair(x, y)
    g = check_positive("gamma", gamma)
    R = _forward(xa, ya, g)
    return float(R[xa.shape[0], ya.shape[0]]), _backward(xa, ya, R, g)


def warping_path(alignment: ArrayLike) -> IntArray:
    """A monotone warping path through an alignment matrix: the one with the largest product of alignments.

    Parameters
    ----------
    alignment : array_like, shape (n, m)

    Returns
    -------
    ndarray of int, shape (k, 2)
        Index pairs ``(i, j)`` from ``(0, 0)`` to ``(n - 1, m - 1)``; each step increases ``i``, ``j`` or both by 1.
    """
    probs = np.asarray(alignment, dtype=float)
    if probs.ndim != 2 or probs.size == 0:
        raise ValueError(f"expected an alignment matrix of shape (n, m), got shape {probs.shape}")
    # Maximise the summed log alignment: every extra cell costs, so the path takes a diagonal step where the
    # alignment does (a plain sum of non-negative entries would favour needless detours).
    return _max_path(np.ascontiguousarray(np.log(np.maximum(probs, 1e-300))))


def pairwise_soft_dtw(sequences: Sequence[ArrayLike], gamma: float = 1.0) -> FloatArray:
    """Symmetric matrix shape (k, k) of Soft-DTW values between every pair of ``sequences`` (zero diagonal)."""
    seqs = [np.ascontiguousarray(as_2d(f"sequences[{i}]", s)) for i, s in enumerate(sequences)]
    k = len(seqs)
    out = np.zeros((k, k))
    for a in range(k):
        for b in range(a + 1, k):
            out[a, b] = out[b, a] = soft_dtw(seqs[a], seqs[b], gamma)
    return out


def medoid_index(distances: ArrayLike, among: Sequence[int] | None = None) -> int:
    """Index of the medoid: the sequence with the smallest summed distance to the others.

    Parameters
    ----------
    distances : array_like, shape (k, k)
        From ``pairwise_soft_dtw``.
    among : sequence of int, optional
        Restrict the choice (and the sums) to these indices, e.g. the training demonstrations of one fold.
    """
    dist = np.asarray(distances, dtype=float)
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1] or dist.shape[0] == 0:
        raise ValueError(f"expected a square distance matrix, got shape {dist.shape}")
    idx = np.arange(dist.shape[0]) if among is None else np.asarray(among, dtype=int)
    if idx.size == 0:
        raise ValueError("need at least one sequence to choose a medoid from")
    sums = dist[np.ix_(idx, idx)].sum(axis=1)
    return int(idx[int(np.argmin(sums))])


def align_to_reference(sequence: ArrayLike, reference: ArrayLike, gamma: float = 1.0) -> FloatArray:
    """Fractional index into ``sequence`` matched to each sample of ``reference`` along a monotone warping path.

    Parameters
    ----------
    sequence : array_like, shape (n, d)
    reference : array_like, shape (m, d)

    Returns
    -------
    ndarray, shape (m,)
        Non-decreasing positions in ``[0, n - 1]``: where several samples of ``sequence`` match one reference sample,
        their mean. Interpolate any signal of ``sequence`` at these positions to put it on the reference's time line.
    """
    _, alignment = soft_dtw_alignment(sequence, reference, gamma)
    path = warping_path(alignment)
    m = alignment.shape[1]
    sums = np.bincount(path[:, 1], weights=path[:, 0].astype(float), minlength=m)
    counts = np.bincount(path[:, 1], minlength=m)
    return np.asarray(sums / counts, dtype=float)


def align_set(sequences: Sequence[ArrayLike], gamma: float = 1.0) -> tuple[int, list[FloatArray]]:
    """Align a set of sequences to their medoid (by Soft-DTW distance).

    Parameters
    ----------
    sequences : sequence of array_like, each shape (n_k, d)
        A multivariate feature per demonstration, e.g. normalised force and progress.

    Returns
    -------
    reference : int
        Index of the medoid.
    positions : list of ndarray, each shape (n_reference,)
        For each sequence, the fractional index matched to each reference sample (``align_to_reference``);
        the reference's own entry is ``arange(n_reference)``.
    """
    if len(sequences) == 0:
        raise ValueError("need at least one sequence to align")
    ref = medoid_index(pairwise_soft_dtw(sequences, gamma))
    reference = np.asarray(sequences[ref], dtype=float)
    positions = [
        np.arange(reference.shape[0], dtype=float) if k == ref else align_to_reference(seq, reference, gamma)
        for k, seq in enumerate(sequences)
    ]
    return ref, positions
