"""The scan reference: 10 mm/s along the user's path, standing still at the model's pauses, in model units."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro import geometry
from sonorepro.control import ConstantProfile, Pause, ScanPlan, ScanReference

START = np.array([0.35, -0.1, 0.045])


def _profile(length_m: float = 0.1, pauses: tuple[Pause, ...] = ()) -> ConstantProfile:
    return ConstantProfile(6.0, 16.0, length_m, pauses)


def test_translation_at_the_plan_speed_without_pauses() -> None:
    plan = ScanPlan.straight(START, START + np.array([0.1, 0.0, 0.0]))
    ref = ScanReference(plan, _profile())
    assert ref.duration_s == pytest.approx(10.0)  # 100 mm at 10 mm/s
    state = ref.state(3.0)
    assert state.plan_arclength_m == pytest.approx(0.03)
    assert np.allclose(state.position, START + np.array([0.03, 0.0, 0.0]))
    assert np.allclose(state.velocity, [0.01, 0.0, 0.0])
    assert state.dwell_s == 0.0
    assert not state.paused
    assert not state.finished
    assert state.model_time_s == pytest.approx(3.0 * 16.0 / 10.0)  # the model's slide is 16 s long
    assert ref.state(10.0).finished


def test_reference_stands_still_for_each_pause_and_counts_dwell() -> None:
    pauses = (Pause(6.0, 9.0, 0.04, 25.0), Pause(12.0, 14.0, 0.08, 22.0))
    plan = ScanPlan.straight(START, START + np.array([0.1, 0.0, 0.0]))
    ref = ScanReference(plan, _profile(pauses=pauses))
    assert ref.pause_spans == [pytest.approx((4.0, 7.0)), pytest.approx((11.0, 13.0))]
    assert ref.duration_s == pytest.approx(10.0 + 3.0 + 2.0)
    during = ref.state(5.5)
    assert during.paused
    assert during.dwell_s == pytest.approx(1.5)
    assert np.allclose(during.velocity, 0.0)
    assert during.plan_arclength_m == pytest.approx(0.04)
    # Inside a pause the model's clock runs through its own pause (6..9 s), second for second.
    assert during.model_time_s == pytest.approx(7.5)
    after = ref.state(8.0)
    assert not after.paused
    assert after.dwell_s == 0.0
    assert after.plan_arclength_m == pytest.approx(0.05)


def test_a_shorter_path_scales_pause_places_and_model_arclength() -> None:
    pauses = (Pause(6.0, 9.0, 0.05, 25.0),)
    plan = ScanPlan.straight(START, START + np.array([0.08, 0.0, 0.0]))
    ref = ScanReference(plan, _profile(length_m=0.1, pauses=pauses))
    arrive, _ = ref.pause_spans[0]
    assert arrive == pytest.approx(4.0)  # half of 80 mm at 10 mm/s
    state = ref.state(2.0)
    assert state.arclength_m == pytest.approx(0.02 * 0.1 / 0.08)


def test_via_points_are_followed_piecewise() -> None:
    via = START + np.array([0.03, 0.04, 0.0])
    end = START + np.array([0.06, 0.0, 0.0])
    plan = ScanPlan.straight(START, end, via=via)
    assert plan.length_m == pytest.approx(0.1)
    ref = ScanReference(plan, _profile(length_m=0.1))
    assert np.allclose(ref.state(5.0).position, via)
    assert np.allclose(ref.state(2.5).velocity, [0.006, 0.008, 0.0])


def test_plan_orientation_holds_the_probe_normal_to_the_surface() -> None:
    plan = ScanPlan.straight(START, START + np.array([0.05, 0.05, 0.0]))
    matrix = geometry.to_matrix(plan.orientation)
    assert np.allclose(matrix[:, 2], [0.0, 0.0, -1.0])  # tcp z into the patient
    assert np.allclose(matrix[:, 0], np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))  # tcp x along the scan


@pytest.mark.parametrize(
    ("pauses", "message"),
    [
        ((Pause(6.0, 9.0, 0.06, 20.0), Pause(10.0, 12.0, 0.04, 20.0)), "out of order"),
        ((Pause(6.0, 9.0, 0.2, 20.0),), "off the path"),
    ],
)
def test_inconsistent_pauses_are_rejected(pauses: tuple[Pause, ...], message: str) -> None:
    plan = ScanPlan.straight(START, START + np.array([0.1, 0.0, 0.0]))
    with pytest.raises(ValueError, match=message):
        ScanReference(plan, _profile(pauses=pauses))


def test_bad_plans_are_rejected() -> None:
    with pytest.raises(ValueError, match="3 finite coordinates"):
        ScanPlan.straight([0.0, 0.0], START)
    with pytest.raises(ValueError, match="must differ"):
        ScanPlan.straight(START, START)
    with pytest.raises(ValueError, match="speed_m_s"):
        ScanPlan.straight(START, START + np.array([0.1, 0.0, 0.0]), speed_m_s=0.5)
    with pytest.raises(ValueError, match="parallel to the surface normal"):
        ScanPlan.straight(START, START + np.array([0.0, 0.0, 0.1]))
