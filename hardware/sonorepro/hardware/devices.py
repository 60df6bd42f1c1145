"""A site's device set from configuration: which devices exist, where they are, and one factory that opens them.

The configuration is a TOML or JSON file (or a dict) validated by ``DeviceSetConfig``; docs/HARDWARE.md documents
the format. ``kind = "sim"`` builds the simulator's ``SimWorld`` (all four devices on one simulated clock);
``kind = "real"`` builds the real drivers for the sections present. Vendor SDKs are imported only for the devices
that are used, and nothing about a site (addresses, ports, paths) is hard-coded.

Example (TOML)::

    kind = "real"

    [robot]
    host = "192.168.1.10"

    [wrench_sensor]
    port = "/dev/ttyUSB0"
"""

from __future__ import annotations

import json
import logging
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from ipaddress import IPv4Address
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sonorepro.hardware.interfaces import Device, DeviceError, PoseTracker, Robot, UltrasoundSource, WrenchSensor

if TYPE_CHECKING:
    from sonorepro.hardware.simulator.world import SimWorld

logger = logging.getLogger(__name__)


class DeviceConfigError(ValueError):
    """The device configuration is missing, unreadable or invalid; the message names each field to fix."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class URConfig(_Section):
    """``[robot]``: a UR e-series arm over RTDE (robot in remote control mode)."""

    host: str = Field(min_length=1, description="The robot controller's IP address or host name.")
    rtde_frequency_hz: float = Field(500.0, gt=0.0, le=500.0)
    servo_lookahead_s: float = Field(0.03, ge=0.03, le=0.2)
    servo_gain: float = Field(2000.0, ge=100.0, le=2000.0)
    max_step_m: float = Field(5e-4, gt=0.0, le=2e-3, description="Largest servo step translation per tick (m).")
    max_step_rad: float = Field(5e-3, gt=0.0, le=2e-2, description="Largest servo step rotation per tick (rad).")
    max_speed_m_s: float = Field(0.25, gt=0.0, le=1.0, description="Upper bound on moveL speed (m/s).")
    max_accel_m_s2: float = Field(1.2, gt=0.0, le=5.0, description="Upper bound on moveL acceleration (m/s^2).")
    reconnect_attempts: int = Field(3, ge=0, le=10)
    reconnect_backoff_s: float = Field(0.5, gt=0.0, le=10.0)


class Hex12Config(_Section):
    """``[wrench_sensor]``: a HEX 12 on a serial port."""

    port: str = Field(min_length=1, description="Serial device: /dev/ttyUSB0, /dev/serial/by-id/..., COM3.")
    baudrate: int = Field(2_000_000, gt=0)
    sample_rate_hz: float = Field(1000.0, gt=0.0)
    torque_unit: Literal["N.mm", "N.m"] = "N.mm"
    buffer_size: int = Field(10_000, ge=100)


class NatNetConfig(_Section):
    """``[tracker]``: one OptiTrack Motive rigid body over NatNet."""

    server_ip: IPv4Address
    local_ip: IPv4Address
    rigid_body_id: int = Field(ge=0, description="The probe rigid body's Streaming ID in Motive.")
    use_multicast: bool = True
    multicast_address: IPv4Address = IPv4Address("239.255.42.99")
    command_port: int = Field(1510, gt=0, lt=65536)
    data_port: int = Field(1511, gt=0, lt=65536)
    connect_timeout_s: float = Field(5.0, gt=0.0, le=60.0)
    position_unit: Literal["m", "mm"] = "m"


class ClariusConfig(_Section):
    """``[ultrasound]``: a Clarius probe through the Cast API."""

    library_dir: Path = Field(description="Folder holding pyclariuscast (and libcast) from the Cast API release.")
    probe_ip: IPv4Address
    probe_port: int = Field(gt=0, lt=65536)
    width: int = Field(640, gt=0, le=4096)
    height: int = Field(480, gt=0, le=4096)
    security_dir: Path = Path("~/.sonorepro/clarius")
    channel_order: Literal["bgra", "rgba"] = "bgra"


class SimConfig(_Section):
    """``[sim]``: the simulated patient and world."""

    patient: str = "phantom-b"
    bmi: float | None = None
    thrombus_at_mm: float | None = None
    thrombus_length_mm: float | None = Field(None, gt=0.0)
    seed: int = 0
    realtime: bool = False
    image_rate_hz: float = Field(25.0, gt=0.0, le=100.0)

    @model_validator(mode="after")
    def _thrombus_complete(self) -> SimConfig:
        if (self.thrombus_at_mm is None) != (self.thrombus_length_mm is None):
            raise ValueError("give both thrombus_at_mm and thrombus_length_mm, or neither")
        return self


class DeviceSetConfig(_Section):
    """A site's devices: ``kind`` "sim" (with an optional ``[sim]`` section) or "real" (with a section for each
    device present: ``[robot]``, ``[wrench_sensor]``, ``[tracker]``, ``[ultrasound]``)."""

    kind: Literal["sim", "real"]
    sim: SimConfig | None = None
    robot: URConfig | None = None
    wrench_sensor: Hex12Config | None = None
    tracker: NatNetConfig | None = None
    ultrasound: ClariusConfig | None = None

    @model_validator(mode="after")
    def _sections_match_kind(self) -> DeviceSetConfig:
        real_sections = [name for name in _REAL_SECTIONS if getattr(self, name) is not None]
        if self.kind == "sim" and real_sections:
            raise ValueError(
                f"kind 'sim' takes only a [sim] section; remove {', '.join(real_sections)} or set kind = 'real'"
            )
        if self.kind == "real":
            if self.sim is not None:
                raise ValueError("kind 'real' takes no [sim] section; remove it or set kind = 'sim'")
            if not real_sections:
                raise ValueError(f"kind 'real' needs at least one device section: {', '.join(_REAL_SECTIONS)}")
        return self


_REAL_SECTIONS = ("robot", "wrench_sensor", "tracker", "ultrasound")


def load_device_config(source: str | Path | Mapping[str, Any]) -> DeviceSetConfig:
    """Read and validate a device configuration from a ``.toml``/``.json`` file or a mapping.

    Raises ``DeviceConfigError`` listing every invalid field (``robot.host: Field required``).
    """
    if isinstance(source, Mapping):
        data: Mapping[str, Any] = source
        origin = "device config"
    else:
        path = Path(source)
        origin = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise DeviceConfigError(f"cannot read the device config {path}: {exc.strerror or exc}") from exc
        try:
            if path.suffix.lower() == ".toml":
                data = tomllib.loads(text)
            elif path.suffix.lower() == ".json":
                data = json.loads(text)
            else:
                raise DeviceConfigError(f"device config {path} must be a .toml or .json file")
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise DeviceConfigError(f"device config {path} is not valid {path.suffix[1:].upper()}: {exc}") from exc
        if not isinstance(data, Mapping):
            raise DeviceConfigError(f"device config {path} must hold a table/object at the top level")
    try:
        return DeviceSetConfig.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in error['loc']) or '(top level)'}: {error['msg']}" for error in exc.errors()
        )
        raise DeviceConfigError(f"invalid {origin}: {problems}") from exc


@dataclass
class DeviceSet:
    """The devices of one site, each optional; ``world`` is the ``SimWorld`` behind them for kind "sim".

    Use as a context manager, or call ``close()``: it disconnects every device, also after an error.
    """

    kind: Literal["sim", "real"]
    robot: Robot | None = None
    wrench_sensor: WrenchSensor | None = None
    tracker: PoseTracker | None = None
    ultrasound: UltrasoundSource | None = None
    world: SimWorld | None = None

    def devices(self) -> list[Device]:
        """The devices present, in connection order (robot, wrench sensor, tracker, ultrasound)."""
        present = (self.robot, self.wrench_sensor, self.tracker, self.ultrasound)
        return [device for device in present if device is not None]

    def connect(self) -> None:
        """Connect every device; on a failure disconnect those already connected and raise it."""
        opened: list[Device] = []
        try:
            for device in self.devices():
                device.connect()
                opened.append(device)
        except BaseException:
            _disconnect_all(reversed(opened))
            raise

    def close(self) -> None:
        """Disconnect every device (in reverse order); raises the first failure after trying them all."""
        _disconnect_all(reversed(self.devices()))

    def __enter__(self) -> DeviceSet:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _disconnect_all(devices: Any) -> None:
    first: BaseException | None = None
    for device in devices:
        try:
            device.disconnect()
        except Exception as exc:  # keep closing the others; the first failure is raised below
            logger.error("disconnecting %s failed: %s", type(device).__name__, exc)
            first = first or exc
    if first is not None:
        raise first


def open_device_set(config: DeviceSetConfig | str | Path | Mapping[str, Any], *, connect: bool = True) -> DeviceSet:
    """Build (and by default connect) the devices ``config`` describes.

    Parameters
    ----------
    config : DeviceSetConfig, path or mapping
        A validated config, or a file/mapping for ``load_device_config``.
    connect : bool
        Connect every device before returning (all or none: a failure disconnects the others).

    Raises
    ------
    DeviceConfigError
        Invalid configuration.
    DeviceError
        A device could not be built or reached; the message says what to check.
    """
    if not isinstance(config, DeviceSetConfig):
        config = load_device_config(config)
    devices = _build_sim(config.sim or SimConfig()) if config.kind == "sim" else _build_real(config)
    if connect:
        devices.connect()
    return devices


def _build_sim(sim: SimConfig) -> DeviceSet:
    try:
        from sonorepro.hardware.simulator.patients import PatientModelError, Thrombus, patient_preset
        from sonorepro.hardware.simulator.world import SimWorld
    except ImportError as exc:
        raise DeviceError(f"the simulator cannot be imported ({exc}); is sonorepro installed completely?") from exc
    thrombus = None
    if sim.thrombus_at_mm is not None and sim.thrombus_length_mm is not None:
        thrombus = Thrombus(at_mm=sim.thrombus_at_mm, length_mm=sim.thrombus_length_mm)
    try:
        patient = patient_preset(sim.patient, bmi=sim.bmi, thrombus=thrombus)
    except PatientModelError as exc:
        raise DeviceConfigError(f"invalid [sim] section: {exc}") from exc
    world = SimWorld(patient, seed=sim.seed, realtime=sim.realtime, image_rate_hz=sim.image_rate_hz)
    return DeviceSet(
        kind="sim",
        robot=world.robot,
        wrench_sensor=world.wrench_sensor,
        tracker=world.tracker,
        ultrasound=world.ultrasound,
        world=world,
    )


def _build_real(config: DeviceSetConfig) -> DeviceSet:
    # Each driver module imports its vendor SDK only on connect; importing the module itself is cheap.
    devices = DeviceSet(kind="real")
    if config.robot is not None:
        from sonorepro.hardware.drivers.ur_rtde import UR5eRobot

        r = config.robot
        devices.robot = UR5eRobot(
            r.host,
            rtde_frequency_hz=r.rtde_frequency_hz,
            servo_lookahead_s=r.servo_lookahead_s,
            servo_gain=r.servo_gain,
            max_step_m=r.max_step_m,
            max_step_rad=r.max_step_rad,
            max_speed_m_s=r.max_speed_m_s,
            max_accel_m_s2=r.max_accel_m_s2,
            reconnect_attempts=r.reconnect_attempts,
            reconnect_backoff_s=r.reconnect_backoff_s,
        )
    if config.wrench_sensor is not None:
        from sonorepro.hardware.drivers.hex12 import Hex12Sensor

        w = config.wrench_sensor
        devices.wrench_sensor = Hex12Sensor(
            w.port,
            baudrate=w.baudrate,
            sample_rate_hz=w.sample_rate_hz,
            torque_to_nm=1e-3 if w.torque_unit == "N.mm" else 1.0,
            buffer_size=w.buffer_size,
        )
    if config.tracker is not None:
        from sonorepro.hardware.drivers.natnet_tracker import NatNetTracker

        t = config.tracker
        devices.tracker = NatNetTracker(
            str(t.server_ip),
            str(t.local_ip),
            t.rigid_body_id,
            use_multicast=t.use_multicast,
            multicast_address=str(t.multicast_address),
            command_port=t.command_port,
            data_port=t.data_port,
            connect_timeout_s=t.connect_timeout_s,
            position_scale=1e-3 if t.position_unit == "mm" else 1.0,
        )
    if config.ultrasound is not None:
        from sonorepro.hardware.drivers.clarius import ClariusUltrasound

        u = config.ultrasound
        devices.ultrasound = ClariusUltrasound(
            u.library_dir,
            str(u.probe_ip),
            u.probe_port,
            width=u.width,
            height=u.height,
            security_dir=u.security_dir,
            channel_order=u.channel_order,
        )
    return devices
