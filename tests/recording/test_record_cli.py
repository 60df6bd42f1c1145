"""``sonorepro record`` end to end on the real-time simulator, and its answers to bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from sonorepro.cli.main import main
from sonorepro.recording import read_recording


def test_records_the_simulator_into_a_closed_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "take.mcap"
    argv = ["record", "--hardware", "sim", "--patient", "phantom-c", "--code", "PX-0042", "--scenario", "standard"]
    code = main([*argv, "--duration", "0.6", "--out", str(out)])
    assert code == 0
    rec = read_recording(out)
    assert rec.metadata["patient"] == "PX-0042"
    assert rec.metadata["sim_patient"] == "phantom-c"
    assert rec.metadata["scenario"] == "standard"
    assert rec.metadata["source"] == "sim"
    assert rec.metadata["force_sign"] == "reaction"
    assert rec.wrench.frame == rec.metadata["wrench_frame"] == "sensor"
    assert len(rec.wrench) > 0
    assert len(rec.pose) > 0
    assert len(rec.images) > 0
    assert len(rec.robot) > 0
    assert not (tmp_path / "take.mcap.partial").exists()
    assert str(out) in capsys.readouterr().out


def test_existing_output_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"keep me")
    assert main(["record", "--out", str(out), "--patient", "phantom-b", "--duration", "0.1", "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me"


def test_unknown_simulated_patient_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "take.mcap"
    assert main(["record", "--hardware", "sim", "--patient", "PX-1", "--duration", "0.1", "--out", str(out)]) == 2
    assert "phantom-c" in capsys.readouterr().err
    assert not out.exists()


def test_invalid_device_config_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "site.toml"
    config.write_text('kind = "real"\n[robot]\nport = 3\n')
    out = tmp_path / "x.mcap"
    assert main(["record", "--out", str(out), "--patient", "P", "--devices", str(config), "--duration", "0.1"]) == 2
    assert "robot" in capsys.readouterr().err
    assert not out.exists()


def test_unreachable_device_is_a_clear_failure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "site.toml"
    config.write_text(f'kind = "real"\n[wrench_sensor]\nport = "{tmp_path / "no-such-tty"}"\n')
    out = tmp_path / "x.mcap"
    assert main(["record", "--out", str(out), "--patient", "P", "--devices", str(config), "--duration", "0.1"]) == 1
    assert "cannot open the devices" in capsys.readouterr().err
    assert not out.exists()
