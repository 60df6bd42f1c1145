"""Tissue mechanics: contact law, damping, friction, vein collapse, thrombus, arterial pulse, input errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sonorepro.hardware.simulator.patients import PRESET_NAMES, Thrombus, patient_preset
from sonorepro.hardware.simulator.tissue import TissueInputError, TissueModel, VesselSection

DOWN = np.array([0.0, 0.0, -1.0])
AT_REST = np.zeros(3)


def section(tissue: TissueModel, name: str, force_n: float, scan_m: float = 0.06, t_s: float = 0.0) -> VesselSection:
    """The named vessel's cross-section under a probe pressing with ``force_n`` straight down at ``scan_m``."""
    tip = tissue.tip_position_for_force(force_n, scan_m)
    contact = tissue.contact(tip, AT_REST, DOWN, t_s)
    return next(s for s in tissue.cross_section(tip, DOWN, contact.indentation_m, t_s) if s.name == name)


def collapse_force(tissue: TissueModel, name: str, scan_m: float = 0.06) -> float:
    """The smallest force on a 0.25 N grid up to 60 N at which the vein's walls touch (inf if never)."""
    for force in np.arange(0.0, 60.0, 0.25):
        if section(tissue, name, float(force), scan_m).half_height_m == 0.0:
            return float(force)
    return math.inf


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_force_grows_monotonically_with_indentation(name: str) -> None:
    tissue = TissueModel(patient_preset(name))
    tip = tissue.tip_position_for_force(0.0, 0.05)
    forces = []
    for d in np.linspace(0.0, 0.012, 121):
        contact = tissue.contact(tip - [0.0, 0.0, d], AT_REST, DOWN, 0.0)
        forces.append(contact.contact_force)
        assert contact.in_contact == (d > 0.0)
        assert contact.indentation_m == pytest.approx(d)
    assert forces[0] == 0.0
    assert np.all(np.diff(forces) > 0.0)
    assert forces[-1] > 20.0


def test_phantom_c_contact_needs_about_5n_and_is_a_few_mm() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    assert tissue.patient.good_contact_force_n == pytest.approx(5.0)
    # 5 N at about 3 mm of indentation: a soft silicone phantom.
    assert 0.002 < tissue.indentation_for_force(5.0, 0.06) < 0.004


def test_phantom_c_vein_collapses_between_20_and_30n_and_the_artery_stays_round() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    target = tissue.patient.target_vein
    force = collapse_force(tissue, target)
    assert 20.0 <= force <= 30.0
    # It flattens progressively on the way, and its walls touch from then on.
    heights = [section(tissue, target, f).half_height_m for f in (0.0, 5.0, 15.0, force - 1.0, force, 35.0)]
    assert heights[0] == pytest.approx(tissue.patient.vessel(target).radius_m)
    assert heights[0] > heights[1] > heights[2] > heights[3] > heights[4] == heights[5] == 0.0
    artery = tissue.patient.vessel("artery")
    assert section(tissue, "artery", 30.0).half_height_m > 0.85 * artery.radius_m


def test_phantom_b_does_not_collapse_at_30n() -> None:
    tissue = TissueModel(patient_preset("phantom-b"))
    assert collapse_force(tissue, "top-vessel") > 30.0


def test_thrombosed_segment_keeps_its_lumen_at_30n_and_the_rest_collapses() -> None:
    patient = patient_preset("phantom-c", thrombus=Thrombus(at_mm=90.0, length_mm=20.0))
    tissue = TissueModel(patient)
    radius = patient.vessel(patient.target_vein).radius_m
    inside = section(tissue, patient.target_vein, 30.0, scan_m=0.090)
    assert inside.thrombosed
    assert inside.half_height_m > 0.85 * radius
    assert inside.compressibility == pytest.approx(patient.thrombus_compressibility)
    outside = section(tissue, patient.target_vein, 30.0, scan_m=0.060)
    assert not outside.thrombosed
    assert outside.compressibility == 1.0
    assert outside.half_height_m == 0.0
    # The occlusion fades in at the segment's ends: the edge is half thrombus.
    edge = section(tissue, patient.target_vein, 30.0, scan_m=0.080)
    assert edge.thrombus_fraction == pytest.approx(0.5)


def test_artery_pulses_at_the_preset_rate_by_5_percent() -> None:
    patient = patient_preset("phantom-c")
    tissue = TissueModel(patient, seed=3)
    t = np.arange(0.0, 20.0, 0.002)
    radius = np.array([section(tissue, "artery", 0.0, t_s=float(ti)).half_width_m for ti in t])
    r0 = patient.vessel("artery").radius_m
    assert radius.max() == pytest.approx(r0 * 1.05, rel=1e-3)
    assert radius.min() == pytest.approx(r0 * 0.95, rel=1e-3)
    spectrum = np.abs(np.fft.rfft(radius - radius.mean()))
    peak_hz = np.fft.rfftfreq(t.size, d=0.002)[np.argmax(spectrum)]
    assert peak_hz == pytest.approx(patient.artery_pulse_hz, abs=0.05)


def test_damping_resists_the_motion() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    tip = tissue.tip_position_for_force(10.0, 0.05)
    static = tissue.contact(tip, AT_REST, DOWN, 0.0).contact_force
    pressing = tissue.contact(tip, np.array([0.0, 0.0, -0.02]), DOWN, 0.0).contact_force
    releasing = tissue.contact(tip, np.array([0.0, 0.0, 0.02]), DOWN, 0.0).contact_force
    assert static == pytest.approx(10.0)
    assert pressing > static > releasing > 0.0
    # Hunt-Crossley: the damping scales with the elastic force, so it vanishes at first touch.
    grazing = tissue.contact(tissue.tip_position_for_force(0.0, 0.05) - [0, 0, 1e-7], [0, 0, -0.1], DOWN, 0.0)
    assert grazing.contact_force < 1e-5
    elastic = tissue.static_force(1e-7, 0.05)
    assert grazing.contact_force == pytest.approx(elastic * (1.0 + 0.1 * tissue.patient.mechanics.damping))
    # A fast retraction cannot make the tissue pull the probe in.
    assert tissue.contact(tip, np.array([0.0, 0.0, 5.0]), DOWN, 0.0).contact_force == 0.0


def test_sliding_friction_opposes_the_velocity_and_is_small() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    tip = tissue.tip_position_for_force(6.0, 0.05)
    sliding = tissue.contact(tip, np.array([0.01, 0.0, 0.0]), DOWN, 0.0)
    fx, fy, fz = sliding.force_on_probe
    assert fx < 0.0
    assert fy == 0.0
    assert fz == pytest.approx(sliding.contact_force)
    assert 0.02 * fz < -fx < 0.2 * fz
    sideways = tissue.contact(tip, np.array([0.0, -0.01, 0.0]), DOWN, 0.0)
    assert sideways.force_on_probe[1] > 0.0
    still = tissue.contact(tip, AT_REST, DOWN, 0.0)
    assert np.all(still.force_on_probe[:2] == 0.0)


def test_no_force_above_the_surface() -> None:
    tissue = TissueModel(patient_preset("forearm"))
    tip = tissue.tip_position_for_force(0.0, 0.05) + np.array([0.0, 0.0, 0.01])
    contact = tissue.contact(tip, np.array([0.0, 0.0, -0.1]), DOWN, 0.0)
    assert not contact.in_contact
    assert contact.contact_force == 0.0
    assert np.all(contact.force_on_probe == 0.0)


@settings(max_examples=60, deadline=None)
@given(force=st.floats(0.0, 40.0), scan_m=st.floats(-0.02, 0.2))
def test_indentation_for_force_inverts_the_static_force(force: float, scan_m: float) -> None:
    tissue = TissueModel(patient_preset("phantom-c"), seed=7)
    d = tissue.indentation_for_force(force, scan_m)
    assert tissue.static_force(d, scan_m) == pytest.approx(force, abs=1e-9)


def test_stiffness_varies_a_little_along_the_scan_and_is_deterministic() -> None:
    patient = patient_preset("phantom-c")
    s = np.linspace(0.0, patient.scan_length_m, 200)
    a = np.array([TissueModel(patient, seed=1).stiffness_at(x) for x in s])
    again = np.array([TissueModel(patient, seed=1).stiffness_at(x) for x in s])
    other = np.array([TissueModel(patient, seed=2).stiffness_at(x) for x in s])
    np.testing.assert_array_equal(a, again)
    assert not np.allclose(a, other)
    k = patient.mechanics.stiffness
    assert np.all(np.abs(a / k - 1.0) <= patient.mechanics.stiffness_variation)
    assert a.std() / k > 0.005


def test_cross_section_follows_the_probe_sideways_and_tissue_moves_toward_it() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    centred = section(tissue, "artery", 0.0)
    tip = tissue.tip_position_for_force(0.0, 0.06, lateral_m=0.004)
    shifted = next(s for s in tissue.cross_section(tip, DOWN, 0.0, 0.0) if s.name == "artery")
    assert shifted.lateral_m == pytest.approx(centred.lateral_m - 0.004)
    assert centred.depth_m == pytest.approx(tissue.patient.vessel("artery").depth_m, abs=2e-4)
    assert section(tissue, "artery", 20.0).depth_m < centred.depth_m - 0.002


def test_a_vein_beside_the_probe_feels_less_force() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    name = tissue.patient.target_vein
    under = section(tissue, name, 15.0)
    tip = tissue.tip_position_for_force(15.0, 0.06, lateral_m=0.015)
    beside = next(s for s in tissue.cross_section(tip, DOWN, tissue.indentation(tip), 0.0) if s.name == name)
    assert beside.half_height_m > under.half_height_m


@pytest.mark.parametrize(
    ("tip", "velocity", "axis", "message"),
    [
        ([0.0, 0.0], AT_REST, DOWN, "tip_position must be a finite vector of shape"),
        ([0.0, 0.0, math.nan], AT_REST, DOWN, "tip_position must be a finite"),
        ([0.0, 0.0, 0.0], [0.0, 0.0, math.inf], DOWN, "tip_velocity must be a finite"),
        ([0.0, 0.0, 0.0], AT_REST, [0.0, 0.0, 0.0], "probe_axis must be a non-zero direction"),
    ],
)
def test_malformed_probe_state_is_refused(tip: list[float], velocity: object, axis: object, message: str) -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    with pytest.raises(TissueInputError, match=message):
        tissue.contact(tip, velocity, axis, 0.0)  # type: ignore[arg-type]


def test_bad_requests_are_refused() -> None:
    tissue = TissueModel(patient_preset("phantom-c"))
    with pytest.raises(TissueInputError, match="force_n must be a finite force >= 0 N"):
        tissue.indentation_for_force(-1.0)
    with pytest.raises(TissueInputError, match="image plane is undefined"):
        tissue.cross_section([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.0, 0.0)
