"""Fixtures for the control tests: the real simulator, a fault-injecting wrapper around its robot, a recorder that
keeps what the loop writes in memory, and small profiles that misbehave on purpose.

The wrapper passes every call through to the real ``SimulatedRobot`` and only breaks what a test names (a frozen
or stale force reading, late ticks, a push on the probe): faults the simulator's ``FaultPlan`` does not offer for
the robot's own sensor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from sonorepro import geometry
from sonorepro.control import ControlConfig, Pause, ScanPlan
from sonorepro.control.profiles import PauseLike
from sonorepro.hardware.interfaces import LoopClock, Pose, RobotState, Wrench
from sonorepro.hardware.simulator import patient_preset
from sonorepro.hardware.simulator.faults import FaultPlan
from sonorepro.hardware.simulator.robot import SimulatedRobot
from sonorepro.hardware.simulator.world import PROBE_DOWN, SimWorld

FloatArray = NDArray[np.float64]
NS = 1_000_000_000


@dataclass
class Faults:
    """What the wrapper breaks, in seconds of world time since creation (None: never)."""

    freeze_at_s: float | None = None  # the wrench repeats its last value from then on (t_ns still advances)
    stale_at_s: float | None = None  # the whole state stops updating from then on
    late_ticks_at_s: float | None = None  # every tick from then on overruns by a period
    late_ticks_until_s: float | None = None  # ... until then (None: to the end)
    push_at_s: float | None = None  # the patient pushes the probe back with push_n from then on, while touching
    push_n: float = 0.0
    push_rate_n_s: float = math.inf  # how fast the push builds up
    state_lag_s: float = 0.0  # states stamped this long before the loop clock's now (a UR stamps them with the
    # controller's clock, a few ms behind the PC's), so robot stamps and tick starts interleave out of order


class FaultyRobot:
    """The simulated UR5e with faults injected on demand; records every servo target it forwards."""

    def __init__(self, world: SimWorld, faults: Faults) -> None:
        self.world = world
        self.inner: SimulatedRobot = world.robot
        self.faults = faults
        self.servo_targets: list[tuple[int, Pose]] = []
        self.stop_calls: list[int] = []  # world time (ns) of every stop() (servoStop)
        self._held: RobotState | None = None

    def _due(self, at_s: float | None) -> bool:
        return at_s is not None and self.world.elapsed_s >= at_s

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    @property
    def connected(self) -> bool:
        return self.inner.connected

    def read_state(self) -> RobotState:
        state = self.inner.read_state()
        if self.faults.state_lag_s:
            state = replace(state, t_ns=state.t_ns - round(self.faults.state_lag_s * NS))
        if self._due(self.faults.stale_at_s):
            self._held = self._held or state
            return self._held
        if self._due(self.faults.freeze_at_s):
            self._held = self._held or state
            return replace(state, tcp_wrench=self._held.tcp_wrench)
        self._held = state
        if self._due(self.faults.push_at_s) and self.world.last_contact.in_contact:
            probe_axis = _probe_axis(state.tcp_pose.orientation)
            assert self.faults.push_at_s is not None
            push = min(self.faults.push_n, self.faults.push_rate_n_s * (self.world.elapsed_s - self.faults.push_at_s))
            force = state.tcp_wrench.force - push * probe_axis
            return replace(state, tcp_wrench=Wrench(force, state.tcp_wrench.torque, state.tcp_wrench.frame))
        return state

    def servo_pose(self, target: Pose) -> Pose:
        self.servo_targets.append((self.world.now_ns(), target))
        return self.inner.servo_pose(target)

    def move_linear(self, target: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        self.inner.move_linear(target, speed_m_s, accel_m_s2)

    def zero_force_sensor(self) -> None:
        self.inner.zero_force_sensor()

    def stop(self) -> None:
        self.stop_calls.append(self.world.now_ns())
        self.inner.stop()

    def loop_clock(self, period_s: float) -> LoopClock:
        return _LateClock(self, self.inner.loop_clock(period_s), period_s)


class _LateClock:
    """The simulator's loop clock, made to overrun every tick once the fault is due."""

    def __init__(self, robot: FaultyRobot, clock: LoopClock, period_s: float) -> None:
        self._robot, self._clock, self.period_s = robot, clock, period_s

    def start_tick(self) -> int:
        return self._clock.start_tick()

    def wait_tick(self, tick_start_ns: int) -> None:
        self._clock.wait_tick(tick_start_ns)
        faults = self._robot.faults
        if self._robot._due(faults.late_ticks_at_s) and not self._robot._due(faults.late_ticks_until_s):
            self._robot.world.advance(self.period_s)

    def now_ns(self) -> int:
        return self._clock.now_ns()


def _probe_axis(orientation: FloatArray) -> FloatArray:
    return geometry.rotate(orientation, np.array([0.0, 0.0, 1.0]))


@dataclass
class MemoryRecorder:
    """Keeps what the loop writes (the ``ScanRecorder`` protocol), for assertions."""

    robot: list[tuple[int, FloatArray, FloatArray]] = field(default_factory=list)
    control: list[dict[str, Any]] = field(default_factory=list)
    events: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)
    images: int = 0

    def write_image(self, t_ns: int, image: NDArray[np.uint8], mm_per_pixel: tuple[float, float]) -> None:
        self.images += 1

    def write_robot(
        self,
        t_ns: int,
        tcp_position: ArrayLike,
        tcp_orientation_wxyz: ArrayLike,
        tcp_force: ArrayLike,
        tcp_torque: ArrayLike,
        joint_positions: ArrayLike,
        mode: str,
    ) -> None:
        self.robot.append((t_ns, np.asarray(tcp_position, float), np.asarray(tcp_orientation_wxyz, float)))

    def write_control(self, t_ns: int, **values: Any) -> None:
        self.control.append({"t_ns": t_ns, **values})

    def write_event(self, t_ns: int, kind: str, data: Mapping[str, Any]) -> None:
        self.events.append((t_ns, kind, dict(data)))

    def column(self, name: str) -> FloatArray:
        return np.array([row[name] for row in self.control], dtype=float)

    def before_retract(self) -> NDArray[np.bool_]:
        """Control rows written before the retract began (the loop records the retract too)."""
        t = np.array([row["t_ns"] for row in self.control])
        starts = [t_ns for t_ns, kind, data in self.events if kind == "phase" and data["phase"] == "retract"]
        return t < starts[0] if starts else np.ones(t.shape, dtype=bool)


class ScriptedProfile:
    """A ``ForceProfile`` whose target is ``base_n`` until ``at_s`` (model time) and ``after`` from then on:
    a model that goes wrong mid-scan (NaN, a runaway value, a target that lifts the probe off)."""

    def __init__(self, base_n: float, at_s: float, after: float, duration_s: float = 4.0, length_m: float = 0.04):
        self.base_n, self.at_s, self.after = base_n, at_s, after
        self.duration_s, self.path_length_m = duration_s, length_m
        self.queries = 0

    @property
    def pauses(self) -> Sequence[PauseLike]:
        return ()

    def reference(self, time_s: float) -> float:
        return min(time_s / self.duration_s, 1.0) * self.path_length_m

    def predict_mean_one(self, time_s: float, arclength_m: float, dwell_s: float) -> float:
        self.queries += 1
        return self.base_n if time_s < self.at_s else self.after

    def predict(self, time_s: ArrayLike, arclength_m: ArrayLike, dwell_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        return np.where(t < self.at_s, self.base_n, self.after), np.zeros(t.shape)


HOME_ABOVE_M = 0.012
"""The robot starts this far above the scan start: the approach takes about 1 s, so a scan starts near 1 s of
world time and faults scheduled at 1.5 s hit it mid-scan."""


def make_world(faults: FaultPlan | None = None, seed: int = 3, home_above_m: float = HOME_ABOVE_M) -> SimWorld:
    """A connected simulated world over phantom C with a fault plan, the probe ``home_above_m`` above the scan
    start."""
    patient = patient_preset("phantom-c")
    start = np.asarray(patient.scan_start, dtype=float)
    home = Pose(start + np.array([0.0, 0.0, home_above_m]), PROBE_DOWN.copy())
    world = SimWorld(patient, seed=seed, faults=faults, home=home)
    world.robot.connect()
    return world


def short_plan(world: SimWorld, length_m: float = 0.04) -> ScanPlan:
    """A straight plan along the patient's scan line."""
    start = np.asarray(world.patient.scan_start, dtype=float)
    return ScanPlan.straight(start, start + np.array([length_m, 0.0, 0.0]))


@dataclass(frozen=True)
class Kit:
    """The test helpers, handed to tests as one fixture (pytest's importlib mode has no sibling imports)."""

    Faults: type[Faults] = Faults
    FaultyRobot: type[FaultyRobot] = FaultyRobot
    MemoryRecorder: type[MemoryRecorder] = MemoryRecorder
    ScriptedProfile: type[ScriptedProfile] = ScriptedProfile
    Pause: type[Pause] = Pause


@pytest.fixture
def kit() -> Kit:
    """Helpers: fault-injecting robot, in-memory recorder, scripted profiles."""
    return Kit()


@pytest.fixture
def world() -> SimWorld:
    """A connected simulated UR5e above phantom C."""
    return make_world()


@pytest.fixture
def world_with() -> Any:
    """Factory for a connected world over phantom C with a ``FaultPlan``."""
    return make_world


@pytest.fixture
def plan_for() -> Any:
    """Factory for a straight plan of a given length along a world's scan line."""
    return short_plan


@pytest.fixture
def config() -> ControlConfig:
    """The paper's defaults."""
    return ControlConfig()
