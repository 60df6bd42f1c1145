"""Force traces: validation, contact span (the learning pipeline's own rule), grids and resampling."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.learning.preprocessing import contact_interval
from sonorepro.metrics.errors import MetricsError, NoContactError
from sonorepro.metrics.trace import ForceTrace, contact_span, resample, since_contact, uniform_grid


def _touch(rate_hz: float = 1000.0, seed: int = 0) -> ForceTrace:
    """Free air, contact at 6 N from 1 s to 4 s, free air again; noisy like a F/T sensor."""
    t = np.arange(0.0, 5.0, 1.0 / rate_hz)
    force = np.where((t >= 1.0) & (t <= 4.0), 6.0, 0.0) + np.random.default_rng(seed).normal(0.0, 0.1, t.size)
    return ForceTrace(t, force)


def test_contact_span_is_the_learning_pipelines_contact_interval() -> None:
    trace = _touch()
    start, stop = contact_interval(trace.force_n)
    assert contact_span(trace) == (trace.t_s[start], trace.t_s[stop - 1])
    assert contact_span(trace) == pytest.approx((1.0, 4.0), abs=2e-3)


def test_since_contact_starts_at_zero_and_keeps_only_contact() -> None:
    aligned = since_contact(_touch())
    assert aligned.t_s[0] == 0.0
    assert aligned.duration_s == pytest.approx(3.0, abs=2e-3)
    assert aligned.force_n.min() > 5.0


def test_no_contact_says_what_to_check() -> None:
    flat = ForceTrace(np.arange(100) * 1e-3, np.full(100, -6.0))  # a reaction force never negated
    with pytest.raises(NoContactError, match="force sign"):
        contact_span(flat)


@pytest.mark.parametrize(
    ("t", "f", "message"),
    [
        ([0.0, 1.0], [1.0], "same shape"),
        ([0.0], [1.0], "at least 2"),
        ([0.0, 1.0, 1.0], [1.0, 2.0, 3.0], "strictly increasing"),
        ([0.0, 1.0], [1.0, np.nan], "NaN"),
    ],
)
def test_bad_traces_are_refused(t: list[float], f: list[float], message: str) -> None:
    with pytest.raises(MetricsError, match=message):
        ForceTrace(np.asarray(t), np.asarray(f))


def test_from_ns_converts_nanoseconds() -> None:
    trace = ForceTrace.from_ns(np.array([0, 500_000_000, 2_000_000_000]), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(trace.t_s, [0.0, 0.5, 2.0])


def test_uniform_grid() -> None:
    np.testing.assert_allclose(uniform_grid(0.1, 50.0), [0.0, 0.02, 0.04, 0.06, 0.08, 0.1])
    np.testing.assert_allclose(uniform_grid(0.01, 50.0), [0.0, 0.01])
    with pytest.raises(MetricsError, match="positive duration"):
        uniform_grid(0.0)


def test_dense_trace_is_averaged_over_each_grid_cell() -> None:
    trace = _touch(rate_hz=1000.0)
    grid = 1.1005 + 0.02 * np.arange(140)  # cell edges fall between samples, so each cell holds 20 of them
    expected = [trace.force_n[np.abs(trace.t_s - g) < 0.01].mean() for g in grid]  # direct cell means
    np.testing.assert_allclose(resample(trace, grid), expected, atol=1e-12)


def test_sparse_trace_is_interpolated() -> None:
    trace = ForceTrace(np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 0.0]))
    np.testing.assert_allclose(resample(trace, np.array([0.0, 0.25, 1.5, 2.0])), [0.0, 2.5, 5.0, 0.0])


def test_grid_outside_the_trace_is_refused() -> None:
    with pytest.raises(MetricsError, match="outside the trace"):
        resample(ForceTrace(np.array([0.0, 1.0]), np.array([0.0, 1.0])), np.array([0.0, 2.0]))
