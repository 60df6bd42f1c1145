"""Preprocessing: zero-phase filter, contact hysteresis, resampling, scan frame, arc length and dwell."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro import geometry
from sonorepro.learning import DemonstrationError, contact_interval, lowpass, prepare


def test_lowpass_has_zero_phase() -> None:
    t = np.arange(0, 10, 0.001)
    slow = np.sin(2 * np.pi * 0.5 * t)
    noisy = slow + 0.5 * np.sin(2 * np.pi * 80 * t)
    filtered = lowpass(noisy, 1000.0, 5.0)
    core = slice(1000, -1000)
    np.testing.assert_allclose(filtered[core], slow[core], atol=5e-3)  # no lag, no 80 Hz left
    with pytest.raises(ValueError, match="cutoff_hz"):
        lowpass(noisy, 1000.0, 600.0)


def test_contact_hysteresis_ignores_chatter() -> None:
    force = np.r_[np.zeros(10), 0.9, 1.2, 0.8, 0.7, 3.0, 0.6, 5.0, 5.0, 0.4, 0.0, 1.1, 0.2]
    # In at the first value above 1.0, out at the first below 0.5; the later blip is a shorter segment.
    assert contact_interval(force) == (11, 18)
    with pytest.raises(DemonstrationError, match="never exceeds"):
        contact_interval(np.zeros(5))
    with pytest.raises(ValueError, match="must not exceed"):
        contact_interval(force, on_n=1.0, off_n=2.0)


def test_prepare_compression_take(compression_demos) -> None:
    demo = compression_demos[0]
    p = prepare(demo, rate_hz=50.0)
    np.testing.assert_allclose(np.diff(p.t_s), 0.02, atol=1e-9)
    assert p.t_s[0] == 0.0
    assert p.force[0] > 0.5
    assert p.force[-1] < 1.5
    # Scan frame: starts at the origin, travels along +x, hardly sideways; orientation expressed in it.
    np.testing.assert_allclose(p.position[0], 0.0, atol=1e-3)
    assert p.position[-1, 0] > 0.05
    assert abs(p.position[-1, 1]) < 0.003
    probe_z = geometry.rotate(p.orientation, np.array([0.0, 0.0, 1.0]))
    assert np.all(probe_z[:, 2] > 0.99)  # the probe axis is the scan frame's z, wobble of a few degrees
    # Arc length only grows, and equals the travel along x; dwell runs only while the probe stands still.
    assert np.all(np.diff(p.arclength_m) >= 0)
    assert p.arclength_m[-1] == pytest.approx(p.position[-1, 0], abs=0.004)
    still = p.dwell_s > 0
    assert np.all(np.diff(p.arclength_m)[still[1:]] == 0)
    # The two compressions: long still segments holding the force peaks.
    assert p.dwell_s.max() > 1.2
    assert p.force[still].max() > 18.0
    assert p.force[~still].max() < 12.0


def test_prepare_rejects_contact_outside_tracking(compression_demos) -> None:
    demo = compression_demos[0]
    from dataclasses import replace

    short = replace(demo, pose_t_s=demo.pose_t_s[:30], position=demo.position[:30], orientation=demo.orientation[:30])
    with pytest.raises(DemonstrationError, match="tracked"):
        prepare(short)
