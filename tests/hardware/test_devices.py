"""Device-set configuration and factory: files, validation errors, the simulator branch and the real branch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sonorepro.hardware.devices import DeviceConfigError, DeviceSetConfig, load_device_config, open_device_set
from sonorepro.hardware.drivers.clarius import ClariusUltrasound
from sonorepro.hardware.drivers.hex12 import Hex12Sensor
from sonorepro.hardware.drivers.natnet_tracker import NatNetTracker
from sonorepro.hardware.drivers.ur_rtde import UR5eRobot
from sonorepro.hardware.interfaces import DeviceError, PoseTracker, Robot, UltrasoundSource, WrenchSensor

REAL_TOML = """
kind = "real"

[robot]
host = "192.0.2.10"
servo_gain = 1500

[wrench_sensor]
port = "/dev/ttyUSB0"

[tracker]
server_ip = "192.0.2.20"
local_ip = "192.0.2.21"
rigid_body_id = 3
position_unit = "mm"

[ultrasound]
library_dir = "/opt/clarius/cast"
probe_ip = "192.0.2.30"
probe_port = 5828
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_toml_json_and_dict_give_the_same_config(tmp_path: Path) -> None:
    from_toml = load_device_config(write(tmp_path / "site.toml", REAL_TOML))
    as_dict = from_toml.model_dump(mode="json")
    from_json = load_device_config(write(tmp_path / "site.json", json.dumps(as_dict)))
    assert from_toml == from_json == load_device_config(as_dict)
    assert from_toml.robot is not None
    assert from_toml.robot.servo_gain == 1500
    assert from_toml.robot.servo_lookahead_s == 0.03  # the paper's servoL defaults fill the rest


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"kind": "real", "robot": {}}, r"robot\.host: Field required"),
        ({"kind": "real", "robot": {"host": "192.0.2.10", "servo_gain": 5000}}, r"robot\.servo_gain"),
        ({"kind": "real", "robot": {"host": "192.0.2.10", "hots": "x"}}, r"robot\.hots: Extra inputs"),
        (
            {"kind": "real", "tracker": {"server_ip": "motive", "local_ip": "192.0.2.21", "rigid_body_id": 1}},
            r"tracker\.server_ip",
        ),
        ({"kind": "real"}, "needs at least one device section"),
        ({"kind": "sim", "robot": {"host": "192.0.2.10"}}, "kind 'sim' takes only a \\[sim\\] section; remove robot"),
        ({"kind": "real", "sim": {}, "robot": {"host": "192.0.2.10"}}, "kind 'real' takes no \\[sim\\] section"),
        ({"kind": "sim", "sim": {"thrombus_at_mm": 30.0}}, "both thrombus_at_mm and thrombus_length_mm"),
        ({"kind": "hospital"}, r"kind: Input should be 'sim' or 'real'"),
    ],
)
def test_invalid_configs_name_the_field_to_fix(config: dict[str, object], message: str) -> None:
    with pytest.raises(DeviceConfigError, match=message):
        load_device_config(config)


def test_unreadable_files_say_why(tmp_path: Path) -> None:
    with pytest.raises(DeviceConfigError, match="cannot read"):
        load_device_config(tmp_path / "missing.toml")
    with pytest.raises(DeviceConfigError, match=r"must be a \.toml or \.json"):
        load_device_config(write(tmp_path / "site.yaml", "kind: sim"))
    with pytest.raises(DeviceConfigError, match="not valid TOML"):
        load_device_config(write(tmp_path / "site.toml", "kind = "))
    with pytest.raises(DeviceConfigError, match="top level"):
        load_device_config(write(tmp_path / "site.json", "[1, 2]"))


def test_sim_set_shares_one_world_and_closes_every_device() -> None:
    devices = open_device_set(
        {"kind": "sim", "sim": {"patient": "phantom-c", "seed": 4, "thrombus_at_mm": 30.0, "thrombus_length_mm": 10.0}}
    )
    with devices:
        assert devices.world is not None
        assert devices.kind == "sim"
        assert devices.robot is devices.world.robot
        assert devices.ultrasound is devices.world.ultrasound
        assert isinstance(devices.robot, Robot)
        assert isinstance(devices.wrench_sensor, WrenchSensor)
        assert isinstance(devices.tracker, PoseTracker)
        assert isinstance(devices.ultrasound, UltrasoundSource)
        assert all(d.connected for d in devices.devices())
        assert devices.world.patient.thrombi  # the configured thrombus reached the patient
        devices.world.advance(0.05)
        assert len(devices.wrench_sensor.drain()) >= 40  # 1 kHz simulated sensor
    assert not any(d.connected for d in devices.devices())


def test_bad_sim_patient_is_a_config_error() -> None:
    with pytest.raises(DeviceConfigError, match="unknown patient preset"):
        open_device_set({"kind": "sim", "sim": {"patient": "phantom-z"}})


def test_real_set_builds_the_configured_drivers(tmp_path: Path) -> None:
    devices = open_device_set(write(tmp_path / "site.toml", REAL_TOML), connect=False)
    assert isinstance(devices.robot, UR5eRobot)
    assert devices.robot.host == "192.0.2.10"
    assert isinstance(devices.wrench_sensor, Hex12Sensor)
    assert isinstance(devices.tracker, NatNetTracker)
    assert devices.tracker.rigid_body_id == 3
    assert isinstance(devices.ultrasound, ClariusUltrasound)
    assert devices.world is None
    assert not any(d.connected for d in devices.devices())


def test_vendor_sdks_are_imported_only_when_a_device_connects(tmp_path: Path) -> None:
    config = write(tmp_path / "site.toml", REAL_TOML)
    code = (
        "import sys\n"
        "from sonorepro.hardware.devices import open_device_set\n"
        f"open_device_set({str(config)!r}, connect=False)\n"
        "vendors = ('rtde_control', 'rtde_receive', 'serial', 'natnet', 'pyclariuscast')\n"
        "print(sorted(m for m in vendors if m in sys.modules))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(["backend", "hardware"])}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True, cwd=Path(__file__).parents[2]
    )
    assert result.stdout.strip() == "[]"


def test_a_device_that_fails_to_connect_leaves_none_connected(tmp_path: Path) -> None:
    master, slave = os.openpty()
    try:
        config = DeviceSetConfig.model_validate(
            {
                "kind": "real",
                "wrench_sensor": {"port": os.ttyname(slave)},
                "ultrasound": {"library_dir": str(tmp_path / "no-cast"), "probe_ip": "192.0.2.30", "probe_port": 5828},
            }
        )
        devices = open_device_set(config, connect=False)
        with pytest.raises(DeviceError, match="Clarius library folder"):
            devices.connect()
        assert devices.wrench_sensor is not None
        assert not devices.wrench_sensor.connected
    finally:
        os.close(slave)
        os.close(master)
