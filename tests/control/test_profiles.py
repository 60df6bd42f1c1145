"""Baseline force profiles and the --controller spec."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.control import ConstantProfile, ForceProfile, Pause, StepProfile, parse_controller

PAUSES = (Pause(0.0, 1.0, 0.0, 6.5), Pause(6.0, 9.0, 0.04, 27.0), Pause(12.0, 14.0, 0.08, 24.0))
TEMPLATE = ConstantProfile(6.0, 16.0, 0.1, PAUSES)


def test_constant_is_constant_and_certain() -> None:
    profile = parse_controller("constant:9", TEMPLATE)
    assert isinstance(profile, ForceProfile)
    mean, var = profile.predict(np.linspace(0, 16, 7), np.zeros(7), np.zeros(7))
    assert np.all(mean == 9.0)
    assert np.all(var == 0.0)
    assert profile.pauses == PAUSES
    assert profile.duration_s == 16.0


def test_step_peaks_during_pauses_with_ramps() -> None:
    profile = parse_controller("step:5:25", TEMPLATE)
    assert isinstance(profile, StepProfile)
    assert profile.predict_mean_one(3.0, 0.0, 0.0) == 5.0
    assert profile.predict_mean_one(0.5, 0.0, 0.0) == 5.0  # standing still at the start is no compression
    assert profile.pauses == PAUSES  # ... but the reference still stands there
    assert profile.predict_mean_one(7.5, 0.0, 0.0) == 25.0
    assert profile.predict_mean_one(13.0, 0.0, 0.0) == 25.0
    assert profile.predict_mean_one(6.25, 0.0, 0.0) == pytest.approx(15.0)  # halfway up the 0.5 s ramp
    mean, _ = profile.predict([3.0, 7.5], [0.0, 0.0], [0.0, 0.0])
    assert np.allclose(mean, [5.0, 25.0])


def test_kmp_spec_returns_the_model_itself() -> None:
    assert parse_controller("kmp", TEMPLATE) is TEMPLATE


@pytest.mark.parametrize("spec", ["constant", "constant:x", "step:5", "step:30:10", "pid", "constant:-3"])
def test_bad_specs_say_what_is_accepted(spec: str) -> None:
    with pytest.raises(ValueError, match="expected 'kmp', 'constant:N' or 'step:BASE:PEAK'"):
        parse_controller(spec, TEMPLATE)


def test_profiles_validate_their_timing() -> None:
    with pytest.raises(ValueError, match="duration_s"):
        ConstantProfile(6.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="start_s < end_s"):
        StepProfile(5.0, 20.0, 10.0, 0.1, (Pause(8.0, 12.0, 0.05, 20.0),))
