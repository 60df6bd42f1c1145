"""Patient presets: the paper's phantoms and the forearm, their validation and their error messages."""

from __future__ import annotations

import dataclasses

import pytest

from sonorepro.hardware.simulator.patients import (
    FOREARM_BMI_RANGE,
    PRESET_NAMES,
    Layer,
    PatientModelError,
    Thrombus,
    forearm_fat_thickness_m,
    patient_preset,
)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_every_preset_is_consistent(name: str) -> None:
    patient = patient_preset(name)
    assert patient.name == name
    assert patient.scan_start[2] == patient.surface_z
    target = patient.vessel(patient.target_vein)
    assert target.kind == "vein"
    # The target vein lies under the scan line, every vessel below the surface and inside the compliant tissue.
    assert target.lateral_m == 0.0
    for vessel in patient.vessels:
        assert vessel.depth_m - vessel.radius_m > 0.0
        assert vessel.depth_m + vessel.radius_m < patient.mechanics.compliant_thickness_m


def test_phantom_b_has_three_10mm_vessels_at_20_30_40mm() -> None:
    patient = patient_preset("phantom-b")
    assert sorted(round(v.depth_m * 1e3) for v in patient.vessels) == [20, 30, 40]
    assert {round(2 * v.radius_m * 1e3) for v in patient.vessels} == {10}
    # Stiff: more than 30 N would be needed to collapse any of them (the paper could not compress phantom B).
    assert min(v.collapse_force_n for v in patient.vessels) > 30.0


def test_phantom_c_veins_are_4_to_8mm_at_10_to_26mm_with_an_artery() -> None:
    patient = patient_preset("phantom-c")
    veins = [v for v in patient.vessels if v.kind == "vein"]
    assert all(4.0 <= 2 * v.radius_m * 1e3 <= 8.0 for v in veins)
    assert all(10.0 <= v.depth_m * 1e3 <= 26.0 for v in veins)
    assert any(v.kind == "artery" for v in patient.vessels)
    assert 20.0 <= patient.vessel(patient.target_vein).collapse_force_n <= 30.0


def test_phantom_b_is_stiffer_than_phantom_c() -> None:
    b, c = patient_preset("phantom-b"), patient_preset("phantom-c")
    assert b.mechanics.exponent == c.mechanics.exponent
    assert b.mechanics.stiffness > 3.0 * c.mechanics.stiffness


def test_forearm_fat_grows_with_bmi_and_pushes_the_vessels_deeper() -> None:
    lean, heavy = patient_preset("forearm", bmi=20.0), patient_preset("forearm", bmi=28.0)
    fat = {p.bmi: p.fat_thickness_m for p in (lean, heavy)}
    assert fat[28.0] > fat[20.0] > 0.0
    assert forearm_fat_thickness_m(24.0) == pytest.approx(0.5 * (fat[20.0] + fat[28.0]))
    assert heavy.vessel("radial-artery").depth_m - lean.vessel("radial-artery").depth_m == pytest.approx(
        fat[28.0] - fat[20.0]
    )
    kinds = {v.kind for v in lean.vessels}
    assert kinds == {"vein", "artery"}
    assert patient_preset("forearm").bmi == 24.0
    assert patient_preset("phantom-b").fat_thickness_m == 0.0
    assert lean.skin_thickness_m > 0.0


def test_thrombus_goes_to_the_target_vein() -> None:
    patient = patient_preset("phantom-c", thrombus=Thrombus(at_mm=60.0, length_mm=20.0))
    assert patient.thrombi_of(patient.target_vein) == (Thrombus(60.0, 20.0),)
    assert patient.thrombi_of("deep-vein") == ()
    assert patient_preset("phantom-c").thrombi == ()


def test_patient_model_is_immutable() -> None:
    patient = patient_preset("phantom-c")
    with pytest.raises(dataclasses.FrozenInstanceError):
        patient.surface_z = 0.0  # type: ignore[misc]


def test_unknown_preset_names_the_known_ones() -> None:
    with pytest.raises(PatientModelError, match=r"unknown patient preset 'phantom-z'.*phantom-b, phantom-c, forearm"):
        patient_preset("phantom-z")


@pytest.mark.parametrize("bmi", [FOREARM_BMI_RANGE[0] - 0.5, FOREARM_BMI_RANGE[1] + 0.5, float("nan")])
def test_forearm_bmi_out_of_range_is_refused(bmi: float) -> None:
    with pytest.raises(PatientModelError, match=r"forearm BMI must be within 20\.\.28"):
        patient_preset("forearm", bmi=bmi)


def test_bmi_for_a_phantom_is_refused() -> None:
    with pytest.raises(PatientModelError, match="only applies to the 'forearm' preset"):
        patient_preset("phantom-c", bmi=24.0)


@pytest.mark.parametrize(
    ("thrombus", "message"),
    [
        (Thrombus(at_mm=5.0, length_mm=20.0), "outside the vein's scanned length 0..180 mm"),
        (Thrombus(at_mm=175.0, length_mm=20.0), "outside the vein's scanned length"),
        (Thrombus(at_mm=60.0, length_mm=0.0), "length_mm must be > 0"),
        (Thrombus(at_mm=60.0, length_mm=10.0, vessel="artery"), "must lie in a vein"),
        (Thrombus(at_mm=60.0, length_mm=10.0, vessel="aorta"), "has no vessel 'aorta'"),
    ],
)
def test_bad_thrombus_is_refused(thrombus: Thrombus, message: str) -> None:
    with pytest.raises(PatientModelError, match=message):
        patient_preset("phantom-c", thrombus=thrombus)


def test_inconsistent_model_is_refused() -> None:
    patient = patient_preset("phantom-c")
    with pytest.raises(PatientModelError, match="must lie on the surface"):
        dataclasses.replace(patient, surface_z=patient.surface_z + 0.01)
    with pytest.raises(PatientModelError, match="is an artery"):
        dataclasses.replace(patient, target_vein="artery")
    with pytest.raises(PatientModelError, match="layer name 'bone marrow' is unknown"):
        dataclasses.replace(patient, layers=(Layer("bone marrow", 0.01, 1.0),))
