"""Force RMSE of a replay against validation demonstrations, and the demonstrations' own spread (paper V-C).

A replay and a demonstration are compared at equal time since contact start: both traces are cut to their own
contact span (``trace.contact_span``, one threshold for both), put on one uniform grid over the span they have in
common, and the RMSE is taken over that grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sonorepro.metrics.errors import MetricsError, NoContactError
from sonorepro.metrics.sources import ForceSource, as_force_trace
from sonorepro.metrics.trace import (
    CONTACT_THRESHOLD_N,
    GRID_RATE_HZ,
    ForceTrace,
    resample,
    since_contact,
    uniform_grid,
)


def rmse(a: ArrayLike, b: ArrayLike) -> float:
    """Root mean square of ``a - b``, both shape (m,), in their units."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise MetricsError(f"expected two non-empty arrays of the same shape (m,), got {x.shape} and {y.shape}")
    return float(np.sqrt(np.mean((x - y) ** 2)))


@dataclass(frozen=True)
class ForceRmse:
    """Force RMSE of one replay against each validation demonstration.

    Attributes
    ----------
    mean, std : float
        Mean and population standard deviation of ``per_demo``, N.
    per_demo : tuple of float
        RMSE against each demonstration in the order given, N.
    span_s : tuple of float
        Common span (time since contact start) each RMSE was taken over, s.
    """

    mean: float
    std: float
    per_demo: tuple[float, ...]
    span_s: tuple[float, ...]


def _aligned_all(sources: Sequence[ForceSource], threshold_n: float, what: str) -> list[ForceTrace]:
    if len(sources) == 0:
        raise MetricsError(f"no {what} given; pass at least one")
    aligned = []
    for i, source in enumerate(sources):
        try:
            aligned.append(since_contact(as_force_trace(source), threshold_n))
        except NoContactError as error:
            raise NoContactError(f"{what} {i}: {error}") from error
    return aligned


def force_rmse(
    scan: ForceSource,
    demos: Sequence[ForceSource],
    *,
    threshold_n: float = CONTACT_THRESHOLD_N,
    rate_hz: float = GRID_RATE_HZ,
) -> ForceRmse:
    """Force RMSE of ``scan`` against each trace in ``demos``, at equal time since contact start.

    Parameters
    ----------
    scan : Recording, Demonstration or ForceTrace
        The replay (its measured contact force, N; see ``sources`` for which stream is read).
    demos : sequence of Recording, Demonstration or ForceTrace
        Validation demonstrations (at least one).
    threshold_n : float
        Contact threshold defining contact start for every trace, N.
    rate_hz : float
        Rate of the common grid, Hz.

    Returns
    -------
    ForceRmse
    """
    replay = _aligned_all([scan], threshold_n, "scan")[0]
    references = _aligned_all(demos, threshold_n, "demonstration")
    per_demo, spans = [], []
    for reference in references:
        span = min(replay.duration_s, reference.duration_s)
        grid = uniform_grid(span, rate_hz)
        per_demo.append(rmse(resample(replay, grid), resample(reference, grid)))
        spans.append(float(grid[-1]))
    values = np.asarray(per_demo)
    return ForceRmse(float(values.mean()), float(values.std()), tuple(per_demo), tuple(spans))


def demo_spread_rmse(
    demos: Sequence[ForceSource], *, threshold_n: float = CONTACT_THRESHOLD_N, rate_hz: float = GRID_RATE_HZ
) -> float:
    """Mean RMSE of the demonstrations' own mean profile against each of them, N.

    The pointwise mean minimises the summed squared error to the demonstrations, so no controller's profile
    scores much below this on the same demonstrations: it is the floor a replay's ``force_rmse.mean`` is read
    against. Taken over the span all demonstrations share (the shortest contact span).

    Raises
    ------
    MetricsError
        Fewer than two demonstrations (one demonstration is its own mean: the spread is undefined, not zero).
    """
    if len(demos) < 2:
        raise MetricsError(f"the demonstrations' spread needs at least 2 demonstrations, got {len(demos)}")
    aligned = _aligned_all(demos, threshold_n, "demonstration")
    grid = uniform_grid(min(trace.duration_s for trace in aligned), rate_hz)
    profiles = np.stack([resample(trace, grid) for trace in aligned])
    mean_profile = profiles.mean(axis=0)
    return float(np.mean([rmse(mean_profile, profile) for profile in profiles]))
