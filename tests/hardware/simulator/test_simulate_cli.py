"""``sonorepro simulate demos``: writes readable recordings (and CoLeCT CSV), refuses bad arguments clearly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sonorepro.cli import simulate
from sonorepro.cli.main import main
from sonorepro.hardware.simulator.patients import PRESET_NAMES
from sonorepro.hardware.simulator.sonographer import SCENARIOS
from sonorepro.recording import read_recording

COLECT_HEADER = (
    "timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,torque_z"
)


def test_cli_choices_are_the_simulators():
    assert tuple(simulate.SCENARIOS) == tuple(SCENARIOS)
    assert set(simulate.PRESETS) == set(PRESET_NAMES)


def test_simulate_demos_writes_readable_recordings_and_colect_csv(tmp_path, capsys):
    out = tmp_path / "demos"
    code = main(
        [
            "simulate",
            "demos",
            "--scenario",
            "standard",
            "--patient",
            "phantom-b",
            "--count",
            "1",
            "--seed",
            "3",
            "--no-images",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out.splitlines()
    mcap = out / "standard-phantom-b-s3-00.mcap"
    assert printed == [f"wrote {mcap} (+ {mcap.with_suffix('.csv').name})"]
    recording = read_recording(mcap)
    meta = recording.metadata
    assert (meta["kind"], meta["source"], meta["scenario"], meta["wrench_frame"], meta["force_sign"]) == (
        "demonstration",
        "sim",
        "standard",
        "sensor",
        "reaction",
    )
    assert json.loads(meta["sim_ground_truth"])["patient_preset"] == "phantom-b"
    assert not recording.recovered
    assert len(recording.images.t_ns) == 0
    assert 15.0 < recording.duration_s < 30.0

    with open(mcap.with_suffix(".csv")) as f:
        assert f.readline().strip() == COLECT_HEADER
    rows = np.loadtxt(mcap.with_suffix(".csv"), delimiter=",", skiprows=1)
    assert rows.shape == (len(recording.wrench.t_ns), 14)
    np.testing.assert_allclose(rows[:, 0], recording.wrench.t_ns / 1e9, atol=1e-9)
    np.testing.assert_allclose(rows[:, 8:11], recording.wrench.force, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(rows[:, 11:14], recording.wrench.torque * 1e3, rtol=1e-7, atol=1e-8)  # N·mm
    assert rows[:, 10].min() < -3.0  # reaction convention: negative while pressing
    tracked = np.any(rows[:, 1:8] != 0.0, axis=1)
    assert 0.9 < tracked.mean() < 1.0  # rows without a fresh tracker frame carry zeros, as the CoLeCT files do
    quat_norm = np.linalg.norm(rows[tracked, 4:8], axis=1)
    np.testing.assert_allclose(quat_norm, 1.0, atol=1e-6)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "standard", "--patient", "phantom-c", "--thrombus", "60", "--out", "x"], "AT_MM:LENGTH_MM"),
        (["--scenario", "standard", "--patient", "phantom-c", "--thrombus", "60:-2", "--out", "x"], "LENGTH_MM > 0"),
        (["--scenario", "surf", "--patient", "phantom-c", "--out", "x"], "invalid choice"),
        (["--scenario", "standard", "--patient", "phantom-c", "--n", "0", "--out", "x"], "between 1 and 1000"),
    ],
)
def test_bad_arguments_are_usage_errors(args, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", "demos", *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_invalid_patient_options_exit_2_with_the_reason(tmp_path, capsys):
    code = main(
        ["simulate", "demos", "--scenario", "standard", "--patient", "phantom-c", "--bmi", "24", "--out", str(tmp_path)]
    )
    assert code == 2
    assert "BMI" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing half-written
