"""Force statistics per phase: contact level, compressions, and the statistics of each phase."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.metrics.errors import MetricsError
from sonorepro.metrics.phases import phase_statistics, phase_statistics_trace
from sonorepro.metrics.trace import ForceTrace


def _dvt_like(peaks: tuple[float, ...] = (25.0, 28.0), seed: int = 0) -> ForceTrace:
    """6 N slide with raised-sine presses of 2.5 s at 4 s and 10 s, 500 Hz, 0.1 N noise, since contact."""
    t = np.arange(0.0, 16.0, 0.002)
    force = np.full(t.size, 6.0)
    for start, peak in zip((4.0, 10.0), peaks, strict=False):
        inside = (t >= start) & (t <= start + 2.5)
        force[inside] += (peak - 6.0) * np.sin(np.pi * (t[inside] - start) / 2.5) ** 2
    return ForceTrace(t, force + np.random.default_rng(seed).normal(0.0, 0.1, t.size))


def test_presses_are_found_with_their_peaks() -> None:
    stats = phase_statistics_trace(_dvt_like())
    # The median of the contact span sits a little above the slide's 6 N when presses take a third of the time.
    assert stats.contact_level_n == pytest.approx(6.0, abs=0.1)
    assert len(stats.compressions) == 2
    for compression, start, peak in zip(stats.compressions, (4.0, 10.0), (25.0, 28.0), strict=True):
        assert compression.peak_s == pytest.approx(start + 1.25, abs=0.05)
        assert compression.peak_force_n == pytest.approx(peak, abs=0.4)
        assert start <= compression.rise_start_s < compression.start_s < compression.peak_s < compression.end_s
        assert compression.rise_start_s == pytest.approx(start + 2.5 * np.arcsin(np.sqrt(0.1)) / np.pi, abs=0.1)


def test_statistics_equal_numpy_over_the_phase_masks() -> None:
    trace = _dvt_like()
    stats = phase_statistics_trace(trace)
    inside = np.zeros(trace.t_s.size, dtype=bool)
    for c in stats.compressions:
        inside |= (trace.t_s >= c.start_s) & (trace.t_s <= c.end_s)
    for phase, mask in ((stats.compression, inside), (stats.contact, ~inside)):
        assert phase is not None
        f = trace.force_n[mask]
        assert (phase.mean_n, phase.std_n, phase.max_n, phase.min_n) == pytest.approx(
            (f.mean(), f.std(), f.max(), f.min())
        )
        assert phase.n_samples == f.size
    assert stats.contact.duration_s + stats.compression.duration_s == pytest.approx(trace.duration_s, abs=0.005)


def test_a_plain_slide_has_no_compression_phase() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 15.0, 0.02)
    slide = ForceTrace(t, 6.0 + 0.7 * np.sin(t) + rng.normal(0.0, 0.15, t.size))  # wobbling hand, no press
    stats = phase_statistics_trace(slide)
    assert stats.compression is None
    assert stats.compressions == ()
    assert stats.contact is not None
    assert stats.contact.n_samples == t.size


def test_phase_statistics_cuts_free_air_first() -> None:
    aligned = _dvt_like()
    t = np.concatenate(
        [np.arange(0.0, 1.0, 0.002), aligned.t_s + 1.0, aligned.t_s[-1] + 1.0 + np.arange(1, 500) * 0.002]
    )
    force = np.concatenate([np.zeros(500), aligned.force_n, np.zeros(499)])
    with_air = phase_statistics(ForceTrace(t, force))
    assert with_air.contact_level_n == pytest.approx(phase_statistics_trace(aligned).contact_level_n, abs=0.01)
    assert with_air.contact is not None
    assert with_air.contact.min_n > 4.0


def test_bad_margin_is_refused() -> None:
    with pytest.raises(MetricsError, match="min_margin_n"):
        phase_statistics_trace(_dvt_like(), min_margin_n=0.0)
