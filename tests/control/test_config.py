"""Configuration defaults are the paper's, and inconsistent settings are refused with a clear message."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from sonorepro.control import ControlConfig, SafetyConfig


def test_defaults_are_the_papers_gains() -> None:
    config = ControlConfig()
    assert config.mass_kg == (2.5, 2.5, 2.5)
    assert config.damping_n_s_m == (500.0, 500.0, 200.0)
    assert config.stiffness_n_m == (270.0, 270.0, 0.0)
    assert config.rate_hz == 500.0
    assert config.period_s == 0.002
    assert config.safety.force_limit_n == 35.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stiffness_n_m": (270.0, 270.0, 50.0)}, "probe axis tracks force"),
        ({"damping_n_s_m": (500.0, 0.0, 200.0)}, "must be positive"),
        ({"contact_threshold_n": 5.0}, "contact_threshold_n"),
        ({"mass_kg": (0.2, 0.2, 0.2)}, "too large"),
        ({"move_speed_m_s": 0.07}, "move_speed_m_s"),  # the streamed move would trip the 60 mm/s speed limit
    ],
)
def test_inconsistent_control_settings_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        ControlConfig(**kwargs)


def test_inconsistent_safety_settings_are_refused() -> None:
    with pytest.raises(ValidationError, match="must not exceed force_limit_n"):
        SafetyConfig(target_cap_n=40.0)
    with pytest.raises(ValidationError, match="below workspace_max_m"):
        SafetyConfig(workspace_min_m=(0.0, 0.0, 0.0), workspace_max_m=(1.0, -1.0, 1.0))
    with pytest.raises(ValidationError, match="retract_speed_m_s"):
        SafetyConfig(retract_speed_m_s=0.1)  # above the 60 mm/s speed limit the streamed retract is checked against
    with pytest.raises(ValidationError):
        SafetyConfig(unknown_limit=3.0)


def test_a_retract_too_short_to_leave_the_tissue_is_refused() -> None:
    with pytest.raises(ValidationError, match="retract_distance_m"):
        SafetyConfig(retract_distance_m=0.003)  # about the tissue's indentation at 5 N on phantom C
