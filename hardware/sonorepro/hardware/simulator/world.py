"""``SimWorld``: one simulated clock, one patient, and every simulated device stepping together.

The physics runs in 1 ms substeps. Each substep moves the probe (carried by the robot, or held by the simulated
sonographer's hand after ``hold_probe``), asks the tissue model for the contact, feeds the robot's F/T sensor and
the probe's sensors, and applies the fault plan. In simulated time the world moves only when advanced (by a loop
clock, ``advance`` or ``advance_to``); in real time its clock is ``time.monotonic_ns()`` and every device call first
lets the physics catch up with the wall clock (``sync``), so no background thread is needed.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sonorepro.hardware.interfaces import Pose
from sonorepro.hardware.simulator.clock import NS_PER_S, seconds_to_ns
from sonorepro.hardware.simulator.faults import FaultPlan
from sonorepro.hardware.simulator.kinematics import quaternion_matrix
from sonorepro.hardware.simulator.patients import PatientModel
from sonorepro.hardware.simulator.robot import RobotConfig, SimulatedRobot
from sonorepro.hardware.simulator.sensors import (
    SimulatedTracker,
    SimulatedUltrasound,
    SimulatedWrenchSensor,
    TrackerConfig,
    UltrasoundConfig,
    WrenchSensorConfig,
)
from sonorepro.hardware.simulator.tissue import Contact, TissueModel

if TYPE_CHECKING:
    from sonorepro.hardware.simulator.ultrasound_image import BModeRenderer

FloatArray = NDArray[np.float64]

SUBSTEP_NS = 1_000_000
"""Physics substep (ns): 1 ms, the rate of the fastest sensor (the 1 kHz F/T)."""

_SUBSTEP_S = SUBSTEP_NS / NS_PER_S

SIM_START_NS = 1_000_000_000
"""Simulated clock at creation (ns). Not zero, so no consumer can get away with assuming streams start at 0."""

PROBE_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
"""Orientation (wxyz) of a probe pointing straight down: tcp x = base x, tcp z = -base z (into the patient)."""

HOME_HEIGHT_M = 0.05
"""The robot starts this far (m) above the start of the patient's scan line, in free air."""


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """Configuration of every simulated device (defaults: the paper's hardware)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    wrench_sensor: WrenchSensorConfig = field(default_factory=WrenchSensorConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    ultrasound: UltrasoundConfig = field(default_factory=UltrasoundConfig)
    T_tracker_base: Pose | None = None  # None: tracker frame = base


class SimWorld:
    """The simulated patient, UR5e, F/T sensor, tracker and scanner on one shared clock.

    Parameters
    ----------
    patient : PatientModel
        The patient or phantom (``patient_preset``).
    seed : int
        Seeds the patient's randomness (tissue variation, arterial pulse phase, speckle): same seed, same patient.
    device_seed : int, optional
        Seeds the devices' noise, drift and dropouts (default: ``seed``); vary it between takes on one patient.
    realtime : bool
        False: simulated time, advanced explicitly (tests, demo generation). True: the monotonic clock (live UI).
    image_rate_hz : float
        Ultrasound frame rate (Hz).
    faults : FaultPlan
        Faults to inject, times in seconds since the world was created.
    config : WorldConfig, optional
        Device noise, limits and rates.
    home : Pose, optional
        Initial robot tcp pose; default 5 cm above the scan start, probe pointing down.
    """

    def __init__(
        self,
        patient: PatientModel,
        *,
        seed: int = 0,
        device_seed: int | None = None,
        realtime: bool = False,
        image_rate_hz: float = 25.0,
        faults: FaultPlan | None = None,
        config: WorldConfig | None = None,
        home: Pose | None = None,
    ) -> None:
        config = config or WorldConfig()
        if image_rate_hz != config.ultrasound.rate_hz:
            uc = config.ultrasound
            config = WorldConfig(
                robot=config.robot,
                wrench_sensor=config.wrench_sensor,
                tracker=config.tracker,
                ultrasound=UltrasoundConfig(image_rate_hz, uc.rows, uc.cols, uc.depth_m, uc.width_m, uc.capacity),
                T_tracker_base=config.T_tracker_base,
            )
        self.patient = patient
        self.seed = int(seed)
        self.realtime = bool(realtime)
        self.faults = faults or FaultPlan()
        self.config = config
        self._lock = threading.RLock()
        self._start_ns = time.monotonic_ns() if self.realtime else SIM_START_NS
        self._t_ns = self._start_ns
        rngs = [
            np.random.default_rng(s)
            for s in np.random.SeedSequence([self.seed if device_seed is None else int(device_seed), 0xDE71CE]).spawn(4)
        ]
        self.tissue = TissueModel(patient, seed=self.seed)
        if home is None:
            home = Pose(
                position=np.asarray(patient.scan_start, dtype=float) + np.array([0.0, 0.0, HOME_HEIGHT_M]),
                orientation=PROBE_DOWN.copy(),
            )
        self.robot = SimulatedRobot(self, rngs[0], config.robot, home)
        self.wrench_sensor = SimulatedWrenchSensor(rngs[1], self.sync, config.wrench_sensor)
        self.tracker = SimulatedTracker(
            rngs[2], self.sync, config.tracker, self._planned(self.faults.tracker_lost), config.T_tracker_base
        )
        self.ultrasound = SimulatedUltrasound(
            rngs[3],
            self.sync,
            config.ultrasound,
            self.tissue,
            self._make_renderer,
            self._planned(self.faults.image_window_dropped),
            self.faults.image_drop_probability,
            render_in_background=self.realtime,
        )
        self._hand: Pose | None = None
        self._hand_velocity = np.zeros(3)
        self._hand_at_ns = self._t_ns
        self._probe_position = home.position.copy()
        self._probe_orientation = home.orientation.copy()
        self._probe_velocity = np.zeros(3)
        self._rotate_probe(self._probe_orientation)
        self.last_contact = Contact(np.zeros(3), 0.0, 0.0, False)
        self._pending_disconnects = sorted(self.faults.disconnects, key=lambda d: d.at_s)
        self._pending_stops = sorted(self.faults.protective_stops_at_s)

    def _make_renderer(self) -> BModeRenderer:
        # Built on first use: a world that records no images never pays for the renderer's set-up.
        from sonorepro.hardware.simulator.ultrasound_image import BModeRenderer

        uc = self.config.ultrasound
        return BModeRenderer(
            self.patient, rows=uc.rows, cols=uc.cols, depth_m=uc.depth_m, width_m=uc.width_m, seed=self.seed
        )

    def _planned(self, lost_at_s: Callable[[float], bool]) -> Callable[[int], bool]:
        return lambda t_ns: lost_at_s((t_ns - self._start_ns) / NS_PER_S)

    # --- time -----------------------------------------------------------------------------------------------
    def now_ns(self) -> int:
        """The world's clock (ns): simulated, or the monotonic clock at the last physics step in real time."""
        return self._t_ns

    @property
    def start_ns(self) -> int:
        """The clock at creation (ns): fault-plan times count from here."""
        return self._start_ns

    @property
    def elapsed_s(self) -> float:
        """Seconds since the world was created (the time base of ``FaultPlan``)."""
        return (self._t_ns - self._start_ns) / NS_PER_S

    def advance(self, dt_s: float) -> None:
        """Step physics and sensors forward by ``dt_s`` seconds of simulated time (whole 1 ms substeps)."""
        if self.realtime:
            raise RuntimeError("advance() is for simulated time; a real-time world follows the monotonic clock")
        if not dt_s >= 0.0:
            raise ValueError(f"dt_s must be >= 0 seconds, got {dt_s!r}")
        self.advance_to(self._t_ns + seconds_to_ns(dt_s))

    def advance_to(self, t_ns: int) -> None:
        """Step physics and sensors up to ``t_ns`` (ns); the clock stops at the last whole substep before it."""
        with self._lock:
            while self._t_ns + SUBSTEP_NS <= t_ns:
                self._step()

    def sync(self) -> None:
        """Real time: catch the physics up with the monotonic clock. Simulated time: nothing."""
        if self.realtime:
            self.advance_to(time.monotonic_ns())

    # --- the probe ------------------------------------------------------------------------------------------
    def hold_probe(self, pose: Pose) -> None:
        """Hand-held mode: the probe is at ``pose`` (tcp in ``base``) from now on; the robot no longer carries it.

        Call it every physics step or so while moving; the probe's velocity is the difference between successive
        poses over the time between them.
        """
        position = np.asarray(pose.position, dtype=float)
        orientation = np.asarray(pose.orientation, dtype=float)
        norm = math.sqrt(float(orientation @ orientation))
        if not (math.isfinite(float(position.sum())) and abs(norm - 1.0) < 1e-3):
            raise ValueError(f"hand pose must be finite with a unit quaternion (wxyz), got {pose}")
        with self._lock:
            if self.realtime:
                self.sync()
            dt_ns = self._t_ns - self._hand_at_ns
            if self._hand is not None and dt_ns > 0:
                self._hand_velocity = (position - self._hand.position) * (NS_PER_S / dt_ns)
            elif self._hand is None:
                self._hand_velocity = np.zeros(3)
            self._hand = Pose(position=position.copy(), orientation=orientation / norm)
            self._hand_at_ns = self._t_ns

    def attach_probe_to_robot(self) -> None:
        """Leave hand-held mode: the probe is on the robot's tcp again."""
        with self._lock:
            self._hand = None

    @property
    def probe_held_by_hand(self) -> bool:
        """True in hand-held mode."""
        return self._hand is not None

    @property
    def probe_axis(self) -> FloatArray:
        """The probe axis (tcp z, into the patient) (3,), unit, in ``base``."""
        return self._probe_R[:, 2].copy()

    @property
    def probe_velocity(self) -> FloatArray:
        """The probe tip's true velocity (3,) m/s in ``base``."""
        return self._probe_velocity.copy()

    @property
    def probe_pose(self) -> Pose:
        """Where the probe tip truly is (ground truth), in ``base``."""
        return Pose(position=self._probe_position.copy(), orientation=self._probe_orientation.copy())

    # --- physics --------------------------------------------------------------------------------------------
    def _step(self) -> None:
        t_ns = self._t_ns + SUBSTEP_NS
        dt_s = _SUBSTEP_S
        t_s = (t_ns - self._start_ns) / NS_PER_S
        self._t_ns = t_ns
        if self._pending_stops or self._pending_disconnects:
            self._apply_faults(t_s, t_ns)
        robot = self.robot
        robot._step(t_ns, dt_s)
        if self._hand is None:
            position, orientation, velocity = robot._position, robot._orientation, robot._velocity
        else:
            position, orientation, velocity = self._hand.position, self._hand.orientation, self._hand_velocity
        if orientation is not self._probe_orientation:
            self._rotate_probe(orientation)
        self._probe_position, self._probe_orientation, self._probe_velocity = position, orientation, velocity
        R = self._probe_R
        # Positions and velocities here come from checked targets and hand poses, and the axis is a column of a
        # rotation matrix: the tissue's float fast path skips re-checking them every substep.
        tip_x, tip_y, tip_z = position.tolist()
        v_x, v_y, v_z = velocity.tolist()
        contact = self.tissue._contact((tip_x, tip_y, tip_z), (v_x, v_y, v_z), self._probe_axis)
        self.last_contact = contact
        robot._sense(t_ns, dt_s, contact.force_on_probe if self._hand is None else np.zeros(3))
        self.wrench_sensor._sample(t_ns, dt_s, contact.force_on_probe, R)
        self.tracker._sample(t_ns, position, orientation)
        self.ultrasound._sample(t_ns, t_s, position, R[:, 2], contact)

    def _rotate_probe(self, orientation: FloatArray) -> None:
        """Cache the probe's rotation matrix and axis (3 floats) for ``orientation``, a unit quaternion wxyz."""
        self._probe_R = quaternion_matrix(orientation)
        a_x, a_y, a_z = self._probe_R[:, 2].tolist()
        self._probe_axis = (a_x, a_y, a_z)

    def _apply_faults(self, t_s: float, t_ns: int) -> None:
        while self._pending_stops and self._pending_stops[0] <= t_s:
            at_s = self._pending_stops.pop(0)
            self.robot._protective_stop(f"protective stop injected by the fault plan at {at_s:g} s", t_ns)
        while self._pending_disconnects and self._pending_disconnects[0].at_s <= t_s:
            device = self._pending_disconnects.pop(0).device
            if device == "robot":
                self.robot._lose_connection()
            elif device == "wrench_sensor":
                self.wrench_sensor._lose_connection(t_ns)
            elif device == "tracker":
                self.tracker._lose_connection(t_ns)
            else:
                self.ultrasound._lose_connection(t_ns)
