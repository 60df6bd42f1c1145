"""The simulated sonographer: a force-controlled human hand that performs the paper's three scan scenarios.

The hand holds the probe perpendicular to the skin and works like a person does: it feels the contact force
(sluggishly) and corrects the probe depth with a PI-like loop of limited bandwidth, with physiological tremor, a
force level that wanders, a speed that varies, and choices that differ between takes (force level, travel, speed,
where and how hard to compress). For a compression it stops, presses until it *sees* the vein collapse on the image
(the tissue model's cross-section) plus a margin, holds, releases and slides on; over a thrombosed segment the vein
never collapses, so it gives up at its own maximum force. The force needed therefore comes from the patient.

Scenarios (paper Section V-B): ``standard`` (constant-force slide, about 6 N), ``compression`` (slide, stop,
compress, slide on; peak about 28 N on phantom-c), ``forearm`` (elbow to wrist with two compressions).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from sonorepro.hardware.interfaces import Pose, PoseSample, UltrasoundFrame, WrenchSample
from sonorepro.hardware.simulator.patients import PatientModel
from sonorepro.hardware.simulator.world import SimWorld

if TYPE_CHECKING:
    from sonorepro.recording import RecordingWriter

FloatArray = NDArray[np.float64]

SCENARIOS: tuple[str, ...] = ("standard", "compression", "forearm")

_DT_S = 0.001  # the hand acts every physics substep
_DRAIN_EVERY_TICKS = 20  # sensors are drained into the recording every 20 ms, as a live recorder does
_COLLAPSED_RATIO = 0.2  # the sonographer calls a vein collapsed when its lumen height is below 20 % of its radius


class SonographerError(ValueError):
    """A scenario or patient the simulated sonographer cannot scan; the message says what to change."""


@dataclass(frozen=True, slots=True)
class TakePlan:
    """What the sonographer decided for one take (all drawn from ``plan_take``'s random generator).

    Lengths in m along the scan line (base x), forces in N, times in s.
    """

    scenario: str
    contact_force_n: float
    start_offset_m: float
    lateral_offset_m: float
    path_length_m: float
    slide_speed_m_s: float
    compression_sites_m: tuple[float, ...]
    compression_margins_n: tuple[float, ...]
    press_rates_n_s: tuple[float, ...]
    hold_s: tuple[float, ...]
    release_s: tuple[float, ...]
    dwell_before_s: tuple[float, ...]
    dwell_after_s: tuple[float, ...]
    max_press_n: float
    reaction_s: float
    approach_height_m: float
    settle_s: float
    tremor_amplitude_m: float
    tremor_hz: tuple[float, float, float]
    wander_n: float
    speed_variation: float
    tilt_rad: float
    kp_m_s_per_n: float
    ki_m_s2_per_n: float
    phases: tuple[float, ...] = field(default=(), repr=False)  # random phases for tremor, wander, speed, tilt


@dataclass(frozen=True, slots=True)
class CompressionRecord:
    """Ground truth of one compression: where (mm along the scan line from the patient's scan start, the
    coordinate ``Thrombus.at_mm`` uses), whether the vein collapsed, at what contact force, and the peak force."""

    at_mm: float
    collapsed: bool
    collapse_force_n: float | None
    peak_force_n: float
    thrombosed: bool


@dataclass(frozen=True, slots=True)
class TakeResult:
    """What one take did: duration (s, first to last sample), the compressions, and the plan it followed."""

    duration_s: float
    contact_start_s: float
    contact_end_s: float
    compressions: tuple[CompressionRecord, ...]
    plan: TakePlan


def _clipped_normal(rng: np.random.Generator, mean: float, sd: float, low: float, high: float) -> float:
    return float(np.clip(rng.normal(mean, sd), low, high))


def plan_take(scenario: str, patient: PatientModel, rng: np.random.Generator) -> TakePlan:
    """Draw one take's human choices for ``scenario`` on ``patient``.

    The spreads follow the paper's own recordings, a little wider (DESIGN.md, "The simulator"): contact force sd
    0.7 N, travel sd about 12 mm, slide duration 15-20 s, compression peaks set by the patient plus a margin with
    sd about 1.3 N, compression timing varying.

    Raises
    ------
    SonographerError
        For an unknown scenario, or a patient whose scan line is too short for it.
    """
    if scenario not in SCENARIOS:
        raise SonographerError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    base_force = patient.good_contact_force_n
    if scenario == "standard":
        force = _clipped_normal(rng, 6.0, 0.7, 3.5, 9.0)
        length = _clipped_normal(rng, 0.105, 0.012, 0.07, 0.15)
        slide_s = _clipped_normal(rng, 17.5, 1.5, 14.0, 21.0)
        sites: list[float] = []
    elif scenario == "compression":
        force = _clipped_normal(rng, base_force, 0.7, 3.0, 9.0)
        length = _clipped_normal(rng, 0.123, 0.012, 0.09, 0.16)
        slide_s = _clipped_normal(rng, 17.5, 1.5, 14.0, 21.0)
        sites = [length * _clipped_normal(rng, 0.5, 0.06, 0.35, 0.65)]
    else:
        force = _clipped_normal(rng, base_force + 0.5, 0.8, 3.0, 9.0)
        length = _clipped_normal(rng, 0.186, 0.02, 0.14, 0.24)
        slide_s = _clipped_normal(rng, 22.0, 2.0, 18.0, 27.0)
        sites = [
            length * _clipped_normal(rng, 0.33, 0.05, 0.2, 0.45),
            length * _clipped_normal(rng, 0.7, 0.05, 0.58, 0.82),
        ]
    start_offset = float(rng.uniform(0.003, 0.012))
    if start_offset + length > patient.scan_length_m - 0.005:
        length = patient.scan_length_m - 0.005 - start_offset
        if length < 0.05:
            raise SonographerError(
                f"patient {patient.name!r} has a scan line of {patient.scan_length_m * 1e3:.0f} mm, too short for "
                f"the {scenario} scenario (needs at least 70 mm)"
            )
        sites = [min(s, 0.8 * length) for s in sites]
    k = len(sites)
    return TakePlan(
        scenario=scenario,
        contact_force_n=force,
        start_offset_m=start_offset,
        lateral_offset_m=float(rng.normal(0.0, 0.0008)),
        path_length_m=length,
        slide_speed_m_s=length / slide_s,
        compression_sites_m=tuple(sites),
        compression_margins_n=tuple(float(m) for m in rng.normal(2.0, 1.1, k).clip(0.3, 5.0)),
        press_rates_n_s=tuple(float(r) for r in rng.normal(11.0, 2.0, k).clip(6.0, 16.0)),
        hold_s=tuple(float(h) for h in rng.uniform(0.4, 1.2, k)),
        release_s=tuple(float(r) for r in rng.uniform(1.0, 2.0, k)),
        dwell_before_s=tuple(float(d) for d in rng.uniform(0.3, 0.9, k)),
        dwell_after_s=tuple(float(d) for d in rng.uniform(0.2, 0.7, k)),
        max_press_n=_clipped_normal(rng, 31.0, 1.0, 28.0, 34.0),
        reaction_s=float(rng.uniform(0.12, 0.25)),
        approach_height_m=float(rng.uniform(0.025, 0.04)),
        settle_s=float(rng.uniform(0.6, 1.2)),
        tremor_amplitude_m=float(rng.uniform(0.02e-3, 0.10e-3)),
        tremor_hz=(float(rng.uniform(7.0, 9.0)), float(rng.uniform(9.0, 11.0)), float(rng.uniform(11.0, 13.0))),
        wander_n=float(rng.uniform(0.2, 0.45)),
        speed_variation=float(rng.uniform(0.08, 0.18)),
        tilt_rad=float(rng.uniform(0.004, 0.015)),
        kp_m_s_per_n=float(rng.uniform(0.0018, 0.0028)),
        ki_m_s2_per_n=float(rng.uniform(0.001, 0.003)),
        phases=tuple(float(p) for p in rng.uniform(0.0, 2.0 * math.pi, 12)),
    )


class _Phase(Enum):
    HOLD_IN_AIR = "hold_in_air"
    DESCEND = "descend"
    SETTLE = "settle"
    SLIDE = "slide"
    DWELL_BEFORE = "dwell_before"
    PRESS = "press"
    HOLD = "hold"
    RELEASE = "release"
    DWELL_AFTER = "dwell_after"
    END_STOP = "end_stop"
    LIFT = "lift"
    DONE = "done"


class SimulatedSonographer:
    """A human hand moving the probe on ``world`` (put into hand-held mode) according to ``plan``.

    Call ``step()`` once per 1 ms physics substep, then advance the world by 1 ms (``perform_take`` does both);
    ``phase_changes`` collects (t_ns, phase) marks for the recording, ``compressions`` what each compression did.
    """

    def __init__(self, world: SimWorld, plan: TakePlan) -> None:
        self.world = world
        self.plan = plan
        patient = world.patient
        self._surface_z = patient.surface_z
        self._start = np.asarray(patient.scan_start, dtype=float) + np.array(
            [plan.start_offset_m, plan.lateral_offset_m, 0.0]
        )
        self._vein = patient.vessel(patient.target_vein)
        self._z = self._surface_z + plan.approach_height_m  # the hand's intended tip height, before tremor
        self._s = 0.0  # distance travelled along the scan (m)
        self._v = 0.0
        self._felt = 0.0
        self._integral = 0.0
        self._phase = _Phase.HOLD_IN_AIR
        self._phase_t = 0.0
        self._t = 0.0
        self._site = 0
        self._target = plan.contact_force_n
        self._release_from = 0.0
        self._peak_goal: float | None = None
        self._collapse_force: float | None = None
        self._site_peak = 0.0
        self._site_at_mm = 0.0
        self._site_thrombosed = False
        self.compressions: list[CompressionRecord] = []
        self.phase_changes: list[tuple[int, str]] = [(world.now_ns(), self._phase.value)]
        self.contact_start_ns: int | None = None
        self.contact_end_ns: int | None = None
        world.hold_probe(self._pose())

    @property
    def done(self) -> bool:
        """True when the probe is lifted off and the take is over."""
        return self._phase is _Phase.DONE

    # --- the human's signals ------------------------------------------------------------------------------------
    def _wave(self, index: int, hz: float) -> float:
        return math.sin(2.0 * math.pi * hz * self._t + self.plan.phases[index])

    def _tremor(self) -> float:
        hz = self.plan.tremor_hz
        return (
            self.plan.tremor_amplitude_m
            * (self._wave(0, hz[0]) + 0.7 * self._wave(1, hz[1]) + 0.5 * self._wave(2, hz[2]))
            / 2.2
        )

    def _wander(self) -> float:
        return self.plan.wander_n * (0.6 * self._wave(3, 0.23) + 0.4 * self._wave(4, 0.51))

    def _pose(self) -> Pose:
        plan = self.plan
        x = self._start[0] + self._s
        y = self._start[1] + 0.0005 * self._wave(5, 0.17)
        z = self._z + self._tremor()
        # Probe down (tcp z = -base z) tilted slightly about base x and y: a person never holds it exactly normal.
        # tilt * down with down = (0, 1, 0, 0) and a tilt (w, tx, ty, 0) is (-tx, w, 0, -ty) (wxyz).
        tilt_x = plan.tilt_rad * self._wave(6, 0.11)
        tilt_y = plan.tilt_rad * self._wave(7, 0.07)
        angle = math.hypot(tilt_x, tilt_y)
        scale = 0.5 if angle == 0.0 else math.sin(0.5 * angle) / angle
        orientation = np.array([-scale * tilt_x, math.cos(0.5 * angle), 0.0, -scale * tilt_y])
        return Pose(position=np.array([x, y, z]), orientation=orientation)

    # --- control ------------------------------------------------------------------------------------------------
    def _enter(self, phase: _Phase) -> None:
        self._phase = phase
        self._phase_t = 0.0
        self.phase_changes.append((self.world.now_ns(), phase.value))

    def _force_loop(self, target: float) -> None:
        """Move the hand along the probe axis to bring the felt force to ``target`` (N)."""
        error = target - self._felt
        self._integral = min(3.0, max(-3.0, self._integral + error * _DT_S))
        speed = self.plan.kp_m_s_per_n * error + self.plan.ki_m_s2_per_n * self._integral
        self._z -= min(0.03, max(-0.03, speed)) * _DT_S

    def _slide(self, stop_at: float) -> bool:
        """Advance along the scan toward ``stop_at`` (m); True once there."""
        plan = self.plan
        cruise = plan.slide_speed_m_s * (
            1.0 + plan.speed_variation * (0.7 * self._wave(8, 0.13) + 0.3 * self._wave(9, 0.37))
        )
        decel = 0.02  # m/s^2: a hand slows down smoothly before a stop
        remaining = stop_at - self._s
        self._v = min(cruise, self._v + decel * 2.0 * _DT_S, math.sqrt(max(0.0, 2.0 * decel * remaining)))
        self._s = min(stop_at, self._s + self._v * _DT_S)
        if stop_at - self._s < 2e-5:
            self._s = stop_at
            self._v = 0.0
            return True
        return False

    def _vein_collapsed(self) -> bool:
        world = self.world
        contact = world.last_contact
        sections = world.tissue.cross_section(
            world.probe_pose.position, world.probe_axis, contact.indentation_m, world.elapsed_s
        )
        for section in sections:
            if section.name == self._vein.name:
                return section.half_height_m < _COLLAPSED_RATIO * self._vein.radius_m
        return False

    def step(self) -> None:
        """One 1 ms tick of the hand: feel, decide, move (the world is advanced by the caller)."""
        plan = self.plan
        contact = self.world.last_contact
        # Felt force: the hand senses the contact force through a sluggish 40 ms low-pass.
        self._felt += (contact.contact_force - self._felt) * (_DT_S / 0.04)
        if contact.in_contact and self.contact_start_ns is None:
            self.contact_start_ns = self.world.now_ns()
        phase = self._phase
        base = plan.contact_force_n + self._wander()
        if phase is _Phase.HOLD_IN_AIR:
            if self._phase_t >= 0.5:
                self._enter(_Phase.DESCEND)
        elif phase is _Phase.DESCEND:
            height = self._z - self._surface_z
            self._z -= min(0.015, 0.002 + 2.0 * max(0.0, height)) * _DT_S
            if contact.in_contact:
                self._enter(_Phase.SETTLE)
        elif phase is _Phase.SETTLE:
            self._force_loop(base)
            if self._phase_t >= plan.settle_s:
                self._enter(_Phase.SLIDE)
        elif phase is _Phase.SLIDE:
            self._force_loop(base)
            if self._site < len(plan.compression_sites_m):
                if self._slide(plan.compression_sites_m[self._site]):
                    self._enter(_Phase.DWELL_BEFORE)
            elif self._slide(plan.path_length_m):
                self._enter(_Phase.END_STOP)
        elif phase is _Phase.DWELL_BEFORE:
            self._force_loop(base)
            if self._phase_t >= plan.dwell_before_s[self._site]:
                self._target = base
                self._peak_goal = None
                self._collapse_force = None
                self._site_peak = 0.0
                pose = self.world.probe_pose
                self._site_at_mm = self.world.tissue.scan_distance_m(pose.position) * 1e3
                self._enter(_Phase.PRESS)
        elif phase is _Phase.PRESS:
            self._press()
        elif phase is _Phase.HOLD:
            self._force_loop(self._target)
            if self._phase_t >= plan.hold_s[self._site]:
                self._release_from = self._target
                self._enter(_Phase.RELEASE)
        elif phase is _Phase.RELEASE:
            fraction = min(1.0, self._phase_t / plan.release_s[self._site])
            # A smooth (cosine) release from the held force back to the sliding force.
            self._force_loop(base + (self._release_from - base) * 0.5 * (1.0 + math.cos(math.pi * fraction)))
            if fraction >= 1.0:
                self._enter(_Phase.DWELL_AFTER)
        elif phase is _Phase.DWELL_AFTER:
            self._force_loop(base)
            if self._phase_t >= plan.dwell_after_s[self._site]:
                self.compressions.append(
                    CompressionRecord(
                        at_mm=round(self._site_at_mm, 3),
                        collapsed=self._collapse_force is not None,
                        collapse_force_n=None if self._collapse_force is None else round(self._collapse_force, 3),
                        peak_force_n=round(self._site_peak, 3),
                        thrombosed=self._site_thrombosed,
                    )
                )
                self._site += 1
                self._enter(_Phase.SLIDE)
        elif phase is _Phase.END_STOP:
            self._force_loop(base)
            if self._phase_t >= 0.3:
                self._enter(_Phase.LIFT)
        elif phase is _Phase.LIFT:
            self._z += 0.02 * _DT_S
            if not contact.in_contact and self.contact_end_ns is None:
                self.contact_end_ns = self.world.now_ns()
            if self._z - self._surface_z >= plan.approach_height_m:
                self._enter(_Phase.DONE)
        if phase in (_Phase.PRESS, _Phase.HOLD, _Phase.RELEASE):
            self._site_peak = max(self._site_peak, contact.contact_force)
        self._t += _DT_S
        self._phase_t += _DT_S
        self.world.hold_probe(self._pose())

    def _press(self) -> None:
        plan = self.plan
        i = self._site
        rate = plan.press_rates_n_s[i]
        # The sonographer watches the image (25 fps) for the vein to collapse, then adds a margin on top of the
        # force it took, reacting with a human delay.
        if self._collapse_force is None and round(self._phase_t / _DT_S) % 40 == 0 and self._vein_collapsed():
            self._collapse_force = self._felt
            self._peak_goal = self._target + rate * plan.reaction_s + plan.compression_margins_n[i]
        goal = plan.max_press_n if self._peak_goal is None else min(self._peak_goal, plan.max_press_n)
        self._target = min(goal, self._target + rate * _DT_S)
        self._force_loop(self._target)
        if self._target >= goal:
            # Reached its goal: the vein collapsed (plus margin), or it would not collapse at the most this person
            # presses, which is what a thrombus looks like.
            self._site_thrombosed = bool(
                self.world.tissue.thrombus_fraction(self._vein.name, self._site_at_mm * 1e-3) >= 0.5
            )
            self._enter(_Phase.HOLD)


class _TakeRecorder:
    """Drains the world's sensors into a ``RecordingWriter`` and keeps what the CoLeCT CSV export needs."""

    def __init__(self, world: SimWorld, writer: RecordingWriter, *, images: bool, keep_for_csv: bool) -> None:
        self.world = world
        self.writer = writer
        self.images = images
        self.wrench: list[WrenchSample] = []
        self.poses: list[PoseSample] = []
        self._keep = keep_for_csv
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def _seen(self, t_ns: int) -> None:
        if self.first_ns is None:
            self.first_ns = t_ns
        self.last_ns = t_ns if self.last_ns is None else max(self.last_ns, t_ns)

    def drain(self) -> None:
        world, writer = self.world, self.writer
        for w in world.wrench_sensor.drain():
            writer.write_wrench(w.t_ns, w.wrench.force, w.wrench.torque, w.wrench.frame)
            self._seen(w.t_ns)
            if self._keep:
                self.wrench.append(w)
        for p in world.tracker.drain():
            writer.write_pose(p.t_ns, p.pose.position, p.pose.orientation, p.valid)
            self._seen(p.t_ns)
            if self._keep:
                self.poses.append(p)
        if self.images:
            frames: list[UltrasoundFrame] = world.ultrasound.drain()
            for f in frames:
                writer.write_image(f.t_ns, f.image, f.mm_per_pixel)
                self._seen(f.t_ns)


def perform_take(
    world: SimWorld, plan: TakePlan, writer: RecordingWriter, *, images: bool = True, linger_s: float = 0.0
) -> TakeResult:
    """Run one take on ``world`` (hand-held mode), streaming every sensor into ``writer``.

    Parameters
    ----------
    linger_s
        How long the sensors keep streaming after the probe is lifted, with the probe held still in the air. A live
        recording passes its idle limit here: like a real take it ends when the operator presses stop (the writer
        raises at its next drain), not when the hand happens to finish.

    Returns
    -------
    TakeResult
    """
    if not math.isfinite(linger_s) or linger_s < 0.0:
        raise SonographerError(f"linger_s must be a finite number of seconds >= 0, got {linger_s!r}")
    recorder = _TakeRecorder(world, writer, images=images, keep_for_csv=False)
    return _run(world, plan, recorder, linger_s=linger_s)


def _run(world: SimWorld, plan: TakePlan, recorder: _TakeRecorder, *, linger_s: float = 0.0) -> TakeResult:
    world.wrench_sensor.connect()
    world.tracker.connect()
    if recorder.images:
        world.ultrasound.connect()
    hand = SimulatedSonographer(world, plan)
    written_phases = 0
    tick = 0
    # A guard against a hand that never finishes (it cannot, but a bug must end in an error, not a hang).
    limit_ticks = int(
        (1.5 * plan.path_length_m / plan.slide_speed_m_s + 30.0 + 15.0 * len(plan.compression_sites_m)) / _DT_S
    )
    while not hand.done:
        hand.step()
        world.advance(_DT_S)
        tick += 1
        if tick % _DRAIN_EVERY_TICKS == 0:
            recorder.drain()
            for t_ns, phase in hand.phase_changes[written_phases:]:
                recorder.writer.write_event(t_ns, "phase", {"phase": phase})
            written_phases = len(hand.phase_changes)
        if tick > limit_ticks:
            raise RuntimeError(f"simulated take did not finish within {limit_ticks * _DT_S:.0f} s (phase stuck)")
    recorder.drain()
    for t_ns, phase in hand.phase_changes[written_phases:]:
        recorder.writer.write_event(t_ns, "phase", {"phase": phase})
    for tick in range(1, round(linger_s / _DT_S) + 1):  # the probe held in the air, sensors still streaming
        world.advance(_DT_S)
        if tick % _DRAIN_EVERY_TICKS == 0:
            recorder.drain()
    recorder.drain()
    first = recorder.first_ns if recorder.first_ns is not None else world.now_ns()
    last = recorder.last_ns if recorder.last_ns is not None else world.now_ns()
    start = hand.contact_start_ns if hand.contact_start_ns is not None else first
    end = hand.contact_end_ns if hand.contact_end_ns is not None else last
    return TakeResult(
        duration_s=(last - first) / 1e9,
        contact_start_s=(start - first) / 1e9,
        contact_end_s=(end - first) / 1e9,
        compressions=tuple(hand.compressions),
        plan=plan,
    )


def ground_truth(patient: PatientModel, plan: TakePlan, *, patient_seed: int) -> dict[str, Any]:
    """The ``sim_ground_truth`` metadata of a take (JSON-able), known before the take starts.

    Distances are mm along the scan line (the vein axis) from the patient's ``scan_start``, the coordinate
    ``Thrombus.at_mm`` uses: ``scan_start_mm`` is where this take touches down, ``compression_sites_mm`` where the
    hand stops to compress (it stops exactly there). What each compression measured (collapse force, peak force)
    is known only afterwards: it is in the recording's final ``sim_outcome`` event.
    """
    return {
        "patient_preset": patient.name,
        "patient_seed": patient_seed,
        "bmi": patient.bmi,
        "target_vein": patient.target_vein,
        "thrombi": [{"at_mm": t.at_mm, "length_mm": t.length_mm, "vessel": t.vessel} for t in patient.thrombi],
        "scenario": plan.scenario,
        "scan_start_mm": round(plan.start_offset_m * 1e3, 3),
        "path_length_mm": round(plan.path_length_m * 1e3, 3),
        "contact_force_n": round(plan.contact_force_n, 3),
        "compression_sites_mm": [round((plan.start_offset_m + c) * 1e3, 3) for c in plan.compression_sites_m],
    }


def outcome(result: TakeResult) -> dict[str, Any]:
    """What a take measured (JSON-able): compressions with collapse and peak forces, contact span (s from the
    first sample)."""
    return {
        "compressions": [asdict(c) for c in result.compressions],
        "contact_start_s": round(result.contact_start_s, 4),
        "contact_end_s": round(result.contact_end_s, 4),
        "duration_s": round(result.duration_s, 4),
    }


def write_colect_csv(path: Path, wrench: list[WrenchSample], poses: list[PoseSample]) -> None:
    """Export a take as the public CoLeCT recorder's CSV: one row per F/T sample, the newest tracker pose on it.

    Columns ``timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,
    torque_z``; timestamp in s, position in m, force in N as the sensor measured it (reaction: z negative while
    pressing), torque in N·mm as the CoLeCT files have it. Pose columns are all zero on rows with no valid tracker
    frame in the last 10 ms (a dropout), as the recorder writes them.
    """
    t_w = np.array([w.t_ns for w in wrench], dtype=np.int64)
    good = [p for p in poses if p.valid]
    rows = np.zeros((len(wrench), 14))
    rows[:, 0] = t_w / 1e9
    rows[:, 8:11] = [w.wrench.force for w in wrench]
    rows[:, 11:14] = np.array([w.wrench.torque for w in wrench]) * 1e3
    if good:
        t_p = np.array([p.t_ns for p in good], dtype=np.int64)
        idx = np.searchsorted(t_p, t_w, side="right") - 1
        fresh = (idx >= 0) & (t_w - t_p[np.maximum(idx, 0)] <= 10_000_000)
        positions = np.array([p.pose.position for p in good])
        quats = np.array([p.pose.orientation for p in good])
        rows[fresh, 1:4] = positions[idx[fresh]]
        rows[fresh, 4:7] = quats[idx[fresh]][:, 1:4]  # x, y, z of wxyz
        rows[fresh, 7] = quats[idx[fresh]][:, 0]
    header = (
        "timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,torque_z"
    )
    tmp = path.with_suffix(path.suffix + ".part")
    np.savetxt(tmp, rows, delimiter=",", header=header, comments="", fmt="%.9g")
    tmp.replace(path)


def record_demonstrations(
    scenario: str,
    patient: PatientModel,
    n: int,
    out_dir: str | Path,
    *,
    seed: int = 0,
    images: bool = True,
    colect_csv: bool = False,
) -> list[Path]:
    """Record ``n`` simulated demonstrations of ``scenario`` on ``patient`` as MCAP files in ``out_dir``.

    Parameters
    ----------
    scenario : str
        ``"standard"``, ``"compression"`` or ``"forearm"``.
    patient : PatientModel
        The patient (``patient_preset``); the same patient for every take.
    n : int
        Number of takes (>= 1).
    out_dir : str or Path
        Created when missing; files are ``<scenario>-<patient>-s<seed>-<i>.mcap``.
    seed : int
        Seeds the patient's tissue and speckle (same for every take) and, per take, the sonographer and sensors.
    images : bool
        Record 25 fps B-mode frames (False: wrench and pose only, several times faster).
    colect_csv : bool
        Also write each take as CoLeCT CSV beside it (same stem, ``.csv``).

    Returns
    -------
    list of Path
        The MCAP files written, in take order.
    """
    from sonorepro.recording import RecordingWriter

    if scenario not in SCENARIOS:
        raise SonographerError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    if not isinstance(n, int) or n < 1:
        raise SonographerError(f"the number of demonstrations must be an integer >= 1, got {n!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SonographerError(f"{out} is a file; give a directory for the recordings")
    names = [f"{scenario}-{patient.name}-s{seed}-{i:02d}" for i in range(n)]
    taken = [
        str(out / f"{name}{ext}") for name in names for ext in (".mcap", ".csv") if (out / f"{name}{ext}").exists()
    ]
    if taken:
        raise SonographerError(
            f"{len(taken)} output file(s) exist already, e.g. {taken[0]}; choose another directory or seed"
        )
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for i, take_seq in enumerate(np.random.SeedSequence([seed, 0x50A0]).spawn(n)):
        human_seed, device_seed = (int(s.generate_state(1)[0]) for s in take_seq.spawn(2))
        plan = plan_take(scenario, patient, np.random.default_rng(human_seed))
        world = SimWorld(patient, seed=seed, device_seed=device_seed)
        path = out / f"{names[i]}.mcap"
        metadata = {
            "kind": "demonstration",
            "patient": f"sim-{patient.name}",
            "scenario": scenario,
            "source": "sim",
            "wrench_frame": "sensor",
            "force_sign": "reaction",
            "sim_seed": str(seed),
            "sim_take": str(i),
            "sim_ground_truth": json.dumps(ground_truth(patient, plan, patient_seed=seed)),
        }
        try:
            with RecordingWriter(path, metadata) as writer:
                recorder = _TakeRecorder(world, writer, images=images, keep_for_csv=colect_csv)
                result = _run(world, plan, recorder)
                writer.write_event(world.now_ns(), "sim_outcome", outcome(result))
            if colect_csv:
                write_colect_csv(path.with_suffix(".csv"), recorder.wrench, recorder.poses)
        except BaseException:
            # A simulated take that failed is worth nothing: leave no half-written file of it behind.
            for leftover in (path, path.with_suffix(".csv")):
                leftover.unlink(missing_ok=True)
            raise
        paths.append(path)
    return paths
