"""Split a contact-aligned force trace into the contact phase and the compressions, and summarise each (paper V-C).

The contact level is the median force over the contact span: a DVT scan spends most of its time sliding at the
contact level, compressions are short excursions above it, so the median is the slide's force even with several
compressions in the trace. A compression is a run of samples above ``level + margin`` where the margin is at least
``min_margin_n`` (so the take-to-take wobble of a plain slide, sd about 0.7 N, is never called a compression) and
otherwise a fixed fraction of the excursion to the highest force (so the threshold scales with a 20 N or a 30 N
press). Runs separated by a short dip are one compression; runs too short to be a deliberate press are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sonorepro.metrics.errors import MetricsError
from sonorepro.metrics.sources import ForceSource, as_force_trace
from sonorepro.metrics.trace import CONTACT_THRESHOLD_N, ForceTrace, since_contact

MIN_MARGIN_N = 3.0
"""Smallest excursion above the contact level that counts as a compression, N."""
MARGIN_FRACTION = 0.3
"""Fraction of (99th percentile force - contact level) used as the margin when that is larger, 1."""
MERGE_GAP_S = 0.3
"""Runs above threshold closer than this are one compression (a wobble at the top of a press), s."""
MIN_DURATION_S = 0.2
"""A deliberate press lasts longer than this; shorter runs are bumps, s."""
RISE_FRACTION = 0.1
"""A press starts when the force last sat within this fraction of its excursion above the contact level, 1."""


@dataclass(frozen=True)
class ForceStats:
    """Summary of the force over one phase: mean, population std, max and min in N; time spent in s."""

    mean_n: float
    std_n: float
    max_n: float
    min_n: float
    duration_s: float
    n_samples: int


@dataclass(frozen=True)
class Compression:
    """One compression of a contact-aligned trace; times in s since contact start.

    Attributes
    ----------
    rise_start_s : float
        Last time before the peak when the force was still at the contact level (within ``RISE_FRACTION`` of the
        excursion): the moment "before the press".
    start_s, end_s : float
        The run above the compression threshold.
    peak_s, peak_force_n : float
        Time and force of the highest sample of the run.
    """

    rise_start_s: float
    start_s: float
    end_s: float
    peak_s: float
    peak_force_n: float


@dataclass(frozen=True)
class PhaseStatistics:
    """Force statistics per phase of one trace.

    Attributes
    ----------
    contact_level_n, compression_threshold_n : float
        The median contact force and the threshold above which samples count as compression, N.
    contact : ForceStats
        Samples of the contact span outside compressions.
    compression : ForceStats or None
        Samples inside compressions; None when the trace has no compression (a plain slide).
    compressions : tuple of Compression
    """

    contact_level_n: float
    compression_threshold_n: float
    contact: ForceStats | None
    compression: ForceStats | None
    compressions: tuple[Compression, ...]


def _stats(trace: ForceTrace, mask: np.ndarray) -> ForceStats | None:
    if not np.any(mask):
        return None
    f = trace.force_n[mask]
    dt = np.gradient(trace.t_s)  # each sample stands for the time around it, so durations add up to the span
    return ForceStats(
        mean_n=float(f.mean()),
        std_n=float(f.std()),
        max_n=float(f.max()),
        min_n=float(f.min()),
        duration_s=float(dt[mask].sum()),
        n_samples=int(f.size),
    )


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges ``(first, last)`` of the True runs of ``mask``."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def find_compressions(
    trace: ForceTrace, *, min_margin_n: float = MIN_MARGIN_N
) -> tuple[float, float, tuple[Compression, ...]]:
    """Contact level, compression threshold and the compressions of a contact-aligned trace.

    Parameters
    ----------
    trace : ForceTrace
        Contact force cut to the contact span (``force.since_contact``), N.
    min_margin_n : float
        Smallest excursion above the contact level that counts as a compression, N.

    Returns
    -------
    (contact_level_n, compression_threshold_n, compressions)
    """
    if not (np.isfinite(min_margin_n) and min_margin_n > 0.0):
        raise MetricsError(f"min_margin_n must be a positive force in N, got {min_margin_n!r}")
    t, f = trace.t_s, trace.force_n
    level = float(np.median(f))
    threshold = level + max(min_margin_n, MARGIN_FRACTION * (float(np.percentile(f, 99)) - level))
    merged: list[list[int]] = []
    for first, last in _runs(f > threshold):
        if merged and t[first] - t[merged[-1][1]] < MERGE_GAP_S:
            merged[-1][1] = last
        else:
            merged.append([first, last])
    compressions = []
    for first, last in merged:
        if t[last] - t[first] < MIN_DURATION_S:
            continue
        peak = first + int(np.argmax(f[first : last + 1]))
        rest = level + RISE_FRACTION * (f[peak] - level)
        calm = np.flatnonzero(f[: first + 1] <= rest)
        rise = int(calm[-1]) if calm.size else 0
        compressions.append(
            Compression(
                rise_start_s=float(t[rise]),
                start_s=float(t[first]),
                end_s=float(t[last]),
                peak_s=float(t[peak]),
                peak_force_n=float(f[peak]),
            )
        )
    return level, threshold, tuple(compressions)


def phase_statistics_trace(trace: ForceTrace, *, min_margin_n: float = MIN_MARGIN_N) -> PhaseStatistics:
    """Force statistics of the contact phase and of the compressions of a contact-aligned trace.

    Parameters
    ----------
    trace : ForceTrace
        Contact force cut to the contact span (``force.since_contact``), N.
    min_margin_n : float
        See ``find_compressions``.

    Returns
    -------
    PhaseStatistics
    """
    level, threshold, compressions = find_compressions(trace, min_margin_n=min_margin_n)
    in_compression = np.zeros(trace.t_s.shape, dtype=bool)
    for c in compressions:
        in_compression |= (trace.t_s >= c.start_s) & (trace.t_s <= c.end_s)
    return PhaseStatistics(
        contact_level_n=level,
        compression_threshold_n=threshold,
        contact=_stats(trace, ~in_compression),
        compression=_stats(trace, in_compression),
        compressions=compressions,
    )


def phase_statistics(
    source: ForceSource, *, threshold_n: float = CONTACT_THRESHOLD_N, min_margin_n: float = MIN_MARGIN_N
) -> PhaseStatistics:
    """Force statistics per phase of a scan or demonstration (a ``Recording``, ``Demonstration`` or trace).

    Parameters
    ----------
    source : Recording, Demonstration or ForceTrace
        Read as in ``sources``; cut to its contact span with ``threshold_n`` (N) first.
    threshold_n, min_margin_n : float
        Contact threshold and smallest compression excursion, N.

    Returns
    -------
    PhaseStatistics
        Compression times in s since contact start.
    """
    return phase_statistics_trace(since_contact(as_force_trace(source), threshold_n), min_margin_n=min_margin_n)
