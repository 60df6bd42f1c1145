"""Device interfaces that control, recording and the server program against.

Real drivers (``sonorepro.hardware.drivers``) and the simulator (``sonorepro.hardware.simulator``) implement these
Protocols, so every feature runs on the simulator first and on hardware unchanged. Frames, units and signs follow
``docs/CONVENTIONS.md``: metres, newtons, ``wxyz`` quaternions, monotonic nanosecond time stamps.

Every sample carries the time stamp of the moment it was measured, never the moment it was read. A device that
has nothing new returns nothing new: it never invents a value (no zeros for a pose that was not tracked).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class DeviceError(RuntimeError):
    """A device failed in a way the caller must handle (lost connection, port vanished, bad data)."""


class DeviceNotConnectedError(DeviceError):
    """An operation needs a connected device; call ``connect()`` first (or use the device as a context manager)."""


class SafetyStopError(DeviceError):
    """The robot is in a protective or emergency stop. Recovery is an operator action, never done by software."""


@dataclass(frozen=True, slots=True)
class Pose:
    """A rigid pose: ``position`` shape (3,) in metres, ``orientation`` shape (4,) unit quaternion ``wxyz``."""

    position: FloatArray
    orientation: FloatArray

    def __post_init__(self) -> None:
        if np.shape(self.position) != (3,):
            raise ValueError(f"expected position of shape (3,), got {np.shape(self.position)}")
        if np.shape(self.orientation) != (4,):
            raise ValueError(f"expected orientation of shape (4,) (wxyz), got {np.shape(self.orientation)}")


@dataclass(frozen=True, slots=True)
class Wrench:
    """Force shape (3,) in N and torque shape (3,) in N·m, expressed in ``frame`` (see docs/CONVENTIONS.md)."""

    force: FloatArray
    torque: FloatArray
    frame: str


@dataclass(frozen=True, slots=True)
class WrenchSample:
    """One force/torque measurement taken at ``t_ns`` (monotonic nanoseconds)."""

    t_ns: int
    wrench: Wrench


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One tracker measurement. ``valid`` is False when the tracker lost the rigid body; the pose is then the last
    one the tracker reported and must not be used as a measurement."""

    t_ns: int
    pose: Pose
    valid: bool


@dataclass(frozen=True, slots=True)
class UltrasoundFrame:
    """One B-mode image: ``image`` uint8 shape (rows, cols), row 0 at the transducer face;
    ``mm_per_pixel`` = (row spacing, column spacing) in millimetres."""

    t_ns: int
    image: NDArray[np.uint8]
    mm_per_pixel: tuple[float, float]


class RobotMode(Enum):
    """What the robot controller reports about its own state."""

    DISCONNECTED = "disconnected"
    IDLE = "idle"
    RUNNING = "running"
    PROTECTIVE_STOP = "protective_stop"
    EMERGENCY_STOP = "emergency_stop"


@dataclass(frozen=True, slots=True)
class RobotState:
    """A snapshot of the robot at ``t_ns``: TCP pose in ``base``, the external wrench on the TCP in ``base``,
    joint angles shape (6,) in radians, and the controller's mode."""

    t_ns: int
    tcp_pose: Pose
    tcp_wrench: Wrench
    joint_positions: FloatArray
    mode: RobotMode
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def stopped_for_safety(self) -> bool:
        """True in a protective or emergency stop."""
        return self.mode in (RobotMode.PROTECTIVE_STOP, RobotMode.EMERGENCY_STOP)


@runtime_checkable
class Device(Protocol):
    """Explicit lifecycle shared by every device."""

    def connect(self) -> None:
        """Open the connection; raises ``DeviceError`` with what to check when the device cannot be reached."""
        ...

    def disconnect(self) -> None:
        """Close the connection and release the device; safe to call twice."""
        ...

    @property
    def connected(self) -> bool:
        """True while the connection is open and the device answers."""
        ...


class LoopClock(Protocol):
    """Paces a fixed-rate loop. On a UR this is ``initPeriod``/``waitPeriod``; on the simulator the simulated clock
    or a monotonic real-time timer. ``start_tick`` returns the tick's start in monotonic nanoseconds."""

    period_s: float

    def start_tick(self) -> int:
        """Mark the start of a tick and return its time stamp (ns)."""
        ...

    def wait_tick(self, tick_start_ns: int) -> None:
        """Sleep until the tick that started at ``tick_start_ns`` has lasted one period."""
        ...

    def now_ns(self) -> int:
        """The clock's current time (ns): the monotonic clock live, the simulated clock in simulation."""
        ...


@runtime_checkable
class Robot(Device, Protocol):
    """A position-streamed robot arm carrying the probe (UR5e through ur-rtde, or the simulated one)."""

    def read_state(self) -> RobotState:
        """The newest state the robot reported. Raises ``DeviceNotConnectedError`` when disconnected."""
        ...

    def servo_pose(self, target: Pose) -> Pose:
        """Stream one servo target (one control tick, servoL on a UR). Returns the pose actually sent, which may be
        clamped by the driver's own limits. Raises ``SafetyStopError`` in a protective or emergency stop."""
        ...

    def move_linear(self, target: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        """Blocking linear move (moveL), for approach and retract outside the servo loop."""
        ...

    def zero_force_sensor(self) -> None:
        """Zero the F/T reading; call in free air only."""
        ...

    def stop(self) -> None:
        """Stop streaming and decelerate (servoStop on a UR). Safe to call in any state."""
        ...

    def loop_clock(self, period_s: float) -> LoopClock:
        """A clock that paces a servo loop at ``period_s`` on this robot."""
        ...


@runtime_checkable
class WrenchSensor(Device, Protocol):
    """A force/torque sensor streaming at up to several kHz (HEX 12 on the handheld probe, or simulated)."""

    def drain(self) -> list[WrenchSample]:
        """Every sample received since the last call, oldest first (the buffer is bounded; overflow is counted
        in ``dropped``)."""
        ...

    def latest(self) -> WrenchSample | None:
        """The newest sample, or None before the first one arrives."""
        ...

    @property
    def dropped(self) -> int:
        """Samples lost to buffer overflow or corrupt frames since connect."""
        ...


@runtime_checkable
class PoseTracker(Device, Protocol):
    """An optical tracker following the probe's rigid body (OptiTrack NatNet, or simulated)."""

    def drain(self) -> list[PoseSample]:
        """Every sample received since the last call, oldest first, invalid ones included (``valid=False``)."""
        ...

    def latest(self) -> PoseSample | None:
        """The newest sample, or None before the first one arrives."""
        ...


@runtime_checkable
class UltrasoundSource(Device, Protocol):
    """An ultrasound scanner delivering B-mode frames (Clarius Cast, or simulated)."""

    def drain(self) -> list[UltrasoundFrame]:
        """Frames received since the last call, oldest first (old frames are dropped, never queued without bound)."""
        ...

    def latest(self) -> UltrasoundFrame | None:
        """The newest frame, or None before the first one arrives."""
        ...


DeviceT = TypeVar("DeviceT", bound=Device)


@contextmanager
def connected(device: DeviceT) -> Iterator[DeviceT]:
    """Connect ``device`` for the duration of a ``with`` block and always disconnect it afterwards."""
    device.connect()
    try:
        yield device
    finally:
        device.disconnect()
