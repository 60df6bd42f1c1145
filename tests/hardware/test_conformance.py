"""One conformance test over every device implementation: real drivers on their fakes, and the simulator's devices.

Each must satisfy its Protocol (runtime_checkable isinstance), follow the lifecycle (connect twice, disconnect
twice, use after disconnect raises ``DeviceNotConnectedError``) and stamp its samples on a monotonic clock.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sonorepro.hardware.drivers.clarius import ClariusUltrasound, load_pyclariuscast
from sonorepro.hardware.drivers.hex12 import Hex12Sensor, encode_frame
from sonorepro.hardware.drivers.natnet_tracker import NatNetTracker
from sonorepro.hardware.drivers.testing import (
    FakeNatNetClient,
    FakeURController,
    RigidBodyFrame,
    bgra_bytes,
    natnet_frame_packet,
    parse_natnet_frame,
    write_fake_pyclariuscast,
)
from sonorepro.hardware.drivers.ur_rtde import UR5eRobot
from sonorepro.hardware.interfaces import (
    Device,
    DeviceNotConnectedError,
    PoseTracker,
    Robot,
    UltrasoundSource,
    WrenchSensor,
)
from sonorepro.hardware.simulator.patients import patient_preset
from sonorepro.hardware.simulator.world import SimWorld


@dataclass
class Case:
    """A device, the Protocol it implements, ``produce()`` (make the device receive data) and ``read()`` (its
    newest time stamps, raising ``DeviceNotConnectedError`` when disconnected)."""

    device: Device
    protocol: type
    produce: Callable[[], None]
    read: Callable[[], list[int]]


def drained(device: WrenchSensor | PoseTracker | UltrasoundSource) -> Callable[[], list[int]]:
    return lambda: [sample.t_ns for sample in device.drain()]


def ur_case(tmp_path: Path) -> Iterator[Case]:
    controller = FakeURController()
    robot = UR5eRobot(
        "192.0.2.10",
        control_factory=controller.RTDEControlInterface,
        receive_factory=controller.RTDEReceiveInterface,
        sleep=lambda s: None,
    )
    yield Case(robot, Robot, lambda: None, lambda: [robot.read_state().t_ns for _ in range(3)])


def hex12_case(tmp_path: Path) -> Iterator[Case]:
    master, slave = os.openpty()
    port = os.ttyname(slave)
    os.close(slave)
    sensor = Hex12Sensor(port)
    counter = iter(range(10**6))

    def produce() -> None:
        values = [next(counter) * 2.0**-12 for _ in range(20)]
        os.write(master, b"".join(encode_frame([fx, 0.0, -5.0], [1.0, 2.0, 3.0], 30.0) for fx in values))
        deadline = time.monotonic() + 10.0  # wait for the bytes to cross the pty (not a timing assertion)
        while time.monotonic() < deadline:
            latest = sensor.latest()
            if latest is not None and latest.wrench.force[0] == values[-1]:
                return
            time.sleep(0.002)

    yield Case(sensor, WrenchSensor, produce, drained(sensor))
    os.close(master)


def natnet_case(tmp_path: Path) -> Iterator[Case]:
    clients: list[FakeNatNetClient] = []

    def factory(**kwargs: object) -> FakeNatNetClient:
        clients.append(FakeNatNetClient(**kwargs))  # type: ignore[arg-type]
        return clients[-1]

    tracker = NatNetTracker("192.0.2.20", "192.0.2.21", 1, client_factory=factory)
    numbers = iter(range(1, 10**6))

    def produce() -> None:
        for _ in range(5):
            n = next(numbers)
            body = RigidBodyFrame(1, (0.1, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), tracking_valid=n % 2 == 0)
            clients[-1].emit(parse_natnet_frame(natnet_frame_packet(n, [body], n / 120)))

    yield Case(tracker, PoseTracker, produce, drained(tracker))


def clarius_case(tmp_path: Path) -> Iterator[Case]:
    write_fake_pyclariuscast(tmp_path / "cast")
    module = load_pyclariuscast(tmp_path / "cast")
    probe = ClariusUltrasound(tmp_path / "cast", "192.0.2.30", 5828, security_dir=tmp_path / "keys")
    stamps = iter(range(1, 10**6))

    def produce() -> None:
        for _ in range(3):
            module.instances[-1].emit(
                bgra_bytes(np.zeros((4, 4), np.uint8)), 4, 4, 64, 100.0, next(stamps) * 40_000_000
            )

    yield Case(probe, UltrasoundSource, produce, drained(probe))


def sim_cases() -> dict[str, Callable[[Path], Iterator[Case]]]:
    def make(attribute: str, protocol: type) -> Callable[[Path], Iterator[Case]]:
        def case(tmp_path: Path) -> Iterator[Case]:
            world = SimWorld(patient_preset("phantom-b"), seed=1)
            device = getattr(world, attribute)
            if attribute == "robot":
                yield Case(device, protocol, lambda: world.advance(0.01), lambda: [device.read_state().t_ns])
            else:
                yield Case(device, protocol, lambda: world.advance(0.1), drained(device))

        return case

    return {
        "sim-robot": make("robot", Robot),
        "sim-wrench": make("wrench_sensor", WrenchSensor),
        "sim-tracker": make("tracker", PoseTracker),
        "sim-ultrasound": make("ultrasound", UltrasoundSource),
    }


CASES: dict[str, Callable[[Path], Iterator[Case]]] = {
    "ur5e": ur_case,
    "hex12": hex12_case,
    "natnet": natnet_case,
    "clarius": clarius_case,
    **sim_cases(),
}


@pytest.fixture(params=sorted(CASES))
def case(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Case]:
    factory = CASES[request.param]
    generator = factory(tmp_path)
    built = next(generator)
    try:
        yield built
    finally:
        built.device.disconnect()
        next(generator, None)


def test_satisfies_its_protocol(case: Case) -> None:
    assert isinstance(case.device, Device)
    assert isinstance(case.device, case.protocol)


def test_lifecycle(case: Case) -> None:
    device = case.device
    assert not device.connected
    with pytest.raises(DeviceNotConnectedError):
        case.read()
    device.connect()
    device.connect()
    assert device.connected
    case.produce()
    case.read()
    device.disconnect()
    device.disconnect()
    assert not device.connected
    with pytest.raises(DeviceNotConnectedError):
        case.read()
    device.connect()  # a device can be connected again after a disconnect
    assert device.connected


def test_timestamps_are_monotonic(case: Case) -> None:
    case.device.connect()
    stamps: list[int] = []
    for _ in range(3):
        case.produce()
        stamps += case.read()
    assert len(stamps) >= 3
    assert all(b > a for a, b in itertools.pairwise(stamps)), "time stamps must strictly increase"
