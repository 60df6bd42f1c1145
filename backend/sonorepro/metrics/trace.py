"""Force traces: contact force over time, the contact span, and resampling onto a common grid.

Every force here is the contact force along the probe axis, +pressing, in newtons (docs/CONVENTIONS.md). Scans
and demonstrations find their contact start with the same function (``contact_span``) and one threshold, so they
align on the same event.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.learning.errors import DemonstrationError
from sonorepro.learning.preprocessing import CONTACT_OFF_N, CONTACT_ON_N, contact_interval
from sonorepro.metrics.errors import MetricsError, NoContactError

FloatArray = NDArray[np.float64]

CONTACT_THRESHOLD_N = CONTACT_ON_N
"""Contact force above which the probe touches the patient, N: the learning pipeline's own threshold, so a replay
and the demonstrations it learnt from start "in contact" at the same event. Contact then lasts until the force
falls below ``CONTACT_OFF_N`` (hysteresis against sensor noise around the threshold)."""

GRID_RATE_HZ = 50.0
"""Rate of the common comparison grid: the learning pipeline's grid (DESIGN.md), well above the force bandwidth of
a hand-held scan (a compression rises in about a second)."""


@dataclass(frozen=True)
class ForceTrace:
    """Contact force over time.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Sample times in seconds, strictly increasing (any origin: the recording's clock or time since contact).
    force_n : ndarray, shape (n,)
        Contact force along the probe axis in N, positive while pressing.
    """

    t_s: FloatArray
    force_n: FloatArray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64)
        f = np.asarray(self.force_n, dtype=np.float64)
        if t.ndim != 1 or f.shape != t.shape:
            raise MetricsError(f"expected t_s and force_n of the same shape (n,), got {t.shape} and {f.shape}")
        if t.size < 2:
            raise MetricsError(f"a force trace needs at least 2 samples, got {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise MetricsError("force trace contains NaN or infinite values; drop or repair those samples first")
        if np.any(np.diff(t) <= 0.0):
            raise MetricsError("force trace times must be strictly increasing; sort and de-duplicate the samples")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "force_n", f)

    @classmethod
    def from_ns(cls, t_ns: ArrayLike, force_n: ArrayLike) -> ForceTrace:
        """Build a trace from integer nanosecond stamps ``t_ns`` shape (n,) and forces ``force_n`` shape (n,) N."""
        return cls(np.asarray(t_ns, dtype=np.int64).astype(np.float64) * 1e-9, np.asarray(force_n, dtype=np.float64))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t_s[-1] - self.t_s[0])


def contact_span(trace: ForceTrace, threshold_n: float = CONTACT_THRESHOLD_N) -> tuple[float, float]:
    """Times of the first and the last sample of the trace's longest contact, found as the learning pipeline does.

    Parameters
    ----------
    trace : ForceTrace
    threshold_n : float
        Contact begins above this force (N) and lasts until the force drops below
        ``min(CONTACT_OFF_N, threshold_n)`` (``sonorepro.learning.preprocessing.contact_interval``).

    Returns
    -------
    (start_s, end_s) : tuple of float
        On the trace's own clock, seconds.

    Raises
    ------
    NoContactError
        The force never exceeds ``threshold_n``, or only for one sample.
    """
    no_contact = (
        f"the force never stays above the contact threshold of {threshold_n:g} N (max "
        f"{float(np.max(trace.force_n)):.3g} N); is the force sign +pressing, and did the probe touch?"
    )
    try:
        start, stop = contact_interval(trace.force_n, on_n=threshold_n, off_n=min(CONTACT_OFF_N, threshold_n))
    except DemonstrationError as error:
        raise NoContactError(no_contact) from error
    if stop - start < 2:
        raise NoContactError(no_contact)
    return float(trace.t_s[start]), float(trace.t_s[stop - 1])


def since_contact(trace: ForceTrace, threshold_n: float = CONTACT_THRESHOLD_N) -> ForceTrace:
    """The trace cut to its contact span, with time measured from contact start (t = 0 s at contact start)."""
    start_s, end_s = contact_span(trace, threshold_n)
    keep = (trace.t_s >= start_s) & (trace.t_s <= end_s)
    return ForceTrace(trace.t_s[keep] - start_s, trace.force_n[keep])


def uniform_grid(duration_s: float, rate_hz: float = GRID_RATE_HZ) -> FloatArray:
    """Grid ``0, 1/rate_hz, ...`` up to and including ``duration_s`` (s), shape (m,), at least 2 points."""
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise MetricsError(f"expected a positive duration to put a grid on, got {duration_s!r} s")
    if not (np.isfinite(rate_hz) and rate_hz > 0.0):
        raise MetricsError(f"expected a positive grid rate, got {rate_hz!r} Hz")
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    if n < 2:  # a span shorter than one grid cell still has its two ends
        return np.array([0.0, duration_s])
    return np.arange(n, dtype=np.float64) / rate_hz


def resample(trace: ForceTrace, grid_s: ArrayLike) -> FloatArray:
    """Force at the grid times, shape (m,) N, grid inside the trace's time range.

    A trace much denser than the grid (a 500 Hz control stream onto a 50 Hz grid) is averaged over each grid
    cell rather than point-sampled, so sensor noise does not alias into the RMSE; a sparse one is interpolated
    linearly.
    """
    grid = np.asarray(grid_s, dtype=np.float64)
    if grid.ndim != 1 or grid.size < 2:
        raise MetricsError(f"expected a grid of shape (m,) with m >= 2, got {grid.shape}")
    tol = 1e-9
    if grid[0] < trace.t_s[0] - tol or grid[-1] > trace.t_s[-1] + tol:
        raise MetricsError(
            f"grid [{grid[0]:.3f}, {grid[-1]:.3f}] s lies outside the trace [{trace.t_s[0]:.3f}, {trace.t_s[-1]:.3f}] s"
        )
    linear = np.interp(grid, trace.t_s, trace.force_n)
    cell = float(np.median(np.diff(grid)))
    if float(np.median(np.diff(trace.t_s))) > cell / 2.0:
        return linear
    cumulative = np.concatenate(([0.0], np.cumsum(trace.force_n)))
    lo = np.searchsorted(trace.t_s, grid - cell / 2.0, side="left")
    hi = np.searchsorted(trace.t_s, grid + cell / 2.0, side="left")
    count = hi - lo
    mean = (cumulative[hi] - cumulative[lo]) / np.maximum(count, 1)
    return np.where(count > 0, mean, linear)
