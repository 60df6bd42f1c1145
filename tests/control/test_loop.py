"""Whole scans on the simulator: force tracking, path tracking, the recording, telemetry that never blocks, and
the variance-aware option."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from sonorepro import geometry
from sonorepro.control import (
    ConstantProfile,
    ControlConfig,
    SafetyConfig,
    ScanPlan,
    StepProfile,
    Telemetry,
    run_scan,
)
from sonorepro.recording import RecordingWriter, read_recording

QUICK_RETRACT = SafetyConfig(retract_distance_m=0.01)

# Measured on phantom C with the UR F/T's noise (sd 0.25 N) and the paper's gains, seeds 3..5: RMSE 0.27..0.30 N
# over the settled part of a 6 N scan, mean error under 0.05 N. The tolerances leave headroom for other seeds.
RMSE_TOLERANCE_N = 0.4
BIAS_TOLERANCE_N = 0.15


def _settled(recorder, settle_s: float = 0.5) -> np.ndarray:
    """Rows of the scan phase from ``settle_s`` after contact on, up to the retract."""
    t = np.array([row["t_ns"] for row in recorder.control]) * 1e-9
    scan_start = next(t_ns for t_ns, kind, data in recorder.events if kind == "phase" and data["phase"] == "scan")
    return (t >= scan_start * 1e-9 + settle_s) & recorder.before_retract()


@pytest.mark.parametrize("seed", [3, 4])
def test_constant_6n_scan_tracks_force_and_path(kit, world_with, plan_for, seed: int) -> None:
    world = world_with(seed=seed)
    plan = plan_for(world, 0.04)
    recorder = kit.MemoryRecorder()
    result = run_scan(
        world.robot, ConstantProfile(6.0, 4.0, 0.04), plan, ControlConfig(safety=QUICK_RETRACT), writer=recorder
    )
    assert result.status == "completed"
    assert result.final_state == "retracted"
    assert result.safety_events == []
    assert result.scan_duration_s == pytest.approx(4.0, abs=0.01)  # 40 mm at 10 mm/s
    settled = _settled(recorder)
    error = recorder.column("contact_force")[settled] - 6.0
    assert np.sqrt(np.mean(error**2)) < RMSE_TOLERANCE_N
    assert abs(np.mean(error)) < BIAS_TOLERANCE_N
    # Position on x/y: the probe stays on the scan line (y) and covers the path (x) within the friction lag
    # (friction ~0.5 N over K = 270 N/m is about 2 mm).
    tcp = np.array([p for _, p, _ in recorder.robot])[settled]
    start = np.asarray(world.patient.scan_start)
    assert np.max(np.abs(tcp[:, 1] - start[1])) < 5e-4
    assert tcp[-1, 0] - start[0] == pytest.approx(0.04, abs=0.004)
    # Orientation held normal to the surface the whole time.
    ori = np.array([q for _, _, q in recorder.robot])
    tilt = np.degrees(np.arccos(np.clip(-geometry.to_matrix(ori)[:, 2, 2], -1.0, 1.0)))
    assert tilt.max() < 0.5


def test_step_profile_pauses_and_compresses(kit, world, plan_for) -> None:
    profile = StepProfile(5.0, 20.0, 4.0, 0.04, (kit.Pause(1.5, 3.0, 0.015, 20.0),))
    recorder = kit.MemoryRecorder()
    result = run_scan(world.robot, profile, plan_for(world, 0.04), ControlConfig(safety=QUICK_RETRACT), writer=recorder)
    assert result.status == "completed"
    assert result.scan_duration_s == pytest.approx(4.0 + 1.5, abs=0.01)  # the pause adds its 1.5 s
    force = recorder.column("contact_force")
    t = (np.array([row["t_ns"] for row in recorder.control]) - recorder.control[0]["t_ns"]) * 1e-9
    tcp_x = np.array([p[0] for _, p, _ in recorder.robot])
    scan_t0 = next(t_ns for t_ns, k, d in recorder.events if k == "phase" and d["phase"] == "scan") * 1e-9
    t_scan = t + recorder.control[0]["t_ns"] * 1e-9 - scan_t0
    hold = (t_scan > 2.1) & (t_scan < 2.45)  # at the peak: pause 1.5 .. 3.0 s, ramps of 0.5 s at both ends
    assert np.mean(force[hold]) == pytest.approx(20.0, abs=0.6)
    assert np.ptp(tcp_x[hold]) < 5e-4  # standing still while compressing
    assert result.max_contact_force_n < 23.0


def test_scan_writes_a_readable_recording_with_images(world, plan_for, tmp_path) -> None:
    path = tmp_path / "scan.mcap"
    world.ultrasound.connect()
    with RecordingWriter(path, {"kind": "scan", "patient": "P-TEST", "source": "sim"}) as writer:
        result = run_scan(
            world.robot,
            ConstantProfile(6.0, 1.5, 0.015),
            plan_for(world, 0.015),
            ControlConfig(safety=QUICK_RETRACT),
            writer=writer,
            ultrasound=world.ultrasound,
        )
    assert result.status == "completed"
    recording = read_recording(path)
    # Every tick is on record: the move to the start, the descent and the scan (``result.ticks``), the retract.
    marks = {(e.data["phase"], e.data.get("stage")): e.t_ns for e in recording.events if e.kind == "phase"}
    t = recording.control.t_ns
    assert recording.robot.t_ns.size == t.size
    assert t[0] <= marks[("approach", "move_to_start")] + 2_000_000
    assert t[-1] >= marks[("done", None)] - 2_000_000
    servoed = (t >= marks[("approach", "descent")]) & (t < marks[("retract", None)])
    assert abs(int(servoed.sum()) - result.ticks) <= 1
    assert np.all(np.diff(t) >= 2_000_000)  # one row per 2 ms tick, never two for one robot state
    assert np.all(np.diff(t[servoed]) == 2_000_000)
    assert recording.images.t_ns.size >= 0.9 * 25 * result.scan_duration_s  # 25 fps while touching
    phases = [(e.data["phase"], e.data.get("stage")) for e in recording.events if e.kind == "phase"]
    assert phases == [
        ("approach", "move_to_start"),
        ("approach", "descent"),
        ("scan", None),
        ("retract", None),
        ("done", None),
    ]
    assert np.max(recording.control.target_force) == pytest.approx(6.0)


def _scan_onto_a_full_disk(kit, world, plan_for, full: Callable[[Any], bool]) -> Any:
    """A 20 mm scan whose recorder raises "No space left on device" on every control row once ``full(it)``."""

    class FullDisk(kit.MemoryRecorder):
        def write_control(self, t_ns: int, **values: Any) -> None:
            if full(self):
                raise OSError(28, "No space left on device")
            super().write_control(t_ns, **values)

    config = ControlConfig(safety=QUICK_RETRACT)
    return run_scan(world.robot, ConstantProfile(6.0, 2.0, 0.02), plan_for(world, 0.02), config, writer=FullDisk())


def test_a_failing_recorder_stops_the_scan_and_retracts(kit, world, plan_for) -> None:
    result = _scan_onto_a_full_disk(kit, world, plan_for, lambda recorder: len(recorder.control) == 1200)
    assert result.status == "failed"
    assert [e.kind.value for e in result.safety_events] == ["internal_fault"]
    assert "No space left" in result.safety_events[0].message
    assert result.final_state == "retracted"
    assert not world.last_contact.in_contact


def test_slow_telemetry_consumer_never_blocks_the_loop(world, plan_for) -> None:
    received: list[Telemetry] = []
    gate = threading.Event()

    def slow(sample: Telemetry) -> None:
        gate.wait(timeout=5.0)  # a UI that hangs until the scan is over
        received.append(sample)

    config = ControlConfig(telemetry_queue=4, safety=QUICK_RETRACT)
    result = run_scan(world.robot, ConstantProfile(6.0, 1.0, 0.01), plan_for(world, 0.01), config, telemetry=slow)
    gate.set()
    assert result.status == "completed"
    assert result.telemetry_dropped > 0  # samples were dropped, not queued without bound, and the scan finished
    deadline = time.monotonic() + 5.0
    while len(received) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert received
    assert all(isinstance(s, Telemetry) for s in received)


class _SpreadProfile(ConstantProfile):
    """A 6 N profile whose demonstrations disagree (std 2 N) in its second half."""

    def predict(self, time_s: Any, arclength_m: Any, dwell_s: Any):
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        return np.full(t.shape, self.force_n), np.where(t > 0.5 * self.duration_s, 4.0, 0.0)


def test_a_recorder_failing_during_the_retract_does_not_stop_the_retract(kit, world, plan_for) -> None:
    def retracting(recorder: Any) -> bool:
        return any(kind == "phase" and data["phase"] == "retract" for _, kind, data in recorder.events)

    result = _scan_onto_a_full_disk(kit, world, plan_for, retracting)
    assert result.status == "completed"
    assert result.final_state == "retracted"  # the full retract, unrecorded
    assert not world.last_contact.in_contact
    assert result.stats["recording_failed"] == 1.0


def test_variance_softening_slows_force_tracking_where_demonstrations_disagree(kit, world_with, plan_for) -> None:
    def run(softening: float):
        world = world_with(seed=5)
        recorder = kit.MemoryRecorder()
        config = ControlConfig(variance_softening=softening, safety=QUICK_RETRACT)
        run_scan(world.robot, _SpreadProfile(6.0, 3.0, 0.03), plan_for(world, 0.03), config, writer=recorder)
        return recorder

    plain, soft = run(0.0), run(1.0)
    assert np.all(soft.column("target_std")[soft.before_retract()][-200:] == pytest.approx(2.0))
    assert np.all(plain.column("target_std") == 0.0)  # the variance is not even queried when the option is off
    # A softer probe axis (damping x (1 + 1 * 2 N) = 3x) moves the command less for the same force noise: the
    # tick-to-tick steps of the commanded depth shrink (the measured force's swings are the sensor's own noise).
    swing_plain = np.std(np.diff(plain.column("commanded_position")[plain.before_retract()][-600:, 2]))
    swing_soft = np.std(np.diff(soft.column("commanded_position")[soft.before_retract()][-600:, 2]))
    assert swing_soft < 0.8 * swing_plain  # measured 0.60 at seed 5


def test_late_ticks_slow_a_streamed_move_instead_of_making_the_robot_sprint(kit, world_with, plan_for) -> None:
    # Three ticks overrun by a period while the arm moves to the start (fewer than the watchdog's five in a row):
    # the move's targets still advance one period per tick, so the commanded speed never exceeds the move speed.
    world = world_with(home_above_m=0.06)
    t0_ns, late_s = world.now_ns(), world.elapsed_s + 0.3
    config = ControlConfig(safety=QUICK_RETRACT)
    robot = kit.FaultyRobot(world, kit.Faults(late_ticks_at_s=late_s, late_ticks_until_s=late_s + 0.011))
    recorder = kit.MemoryRecorder()
    result = run_scan(robot, ConstantProfile(6.0, 1.0, 0.01), plan_for(world, 0.01), config, writer=recorder)
    assert result.status == "completed", result.safety_events
    window = [(t, p.position) for t, p in robot.servo_targets if t < t0_ns + 600_000_000]
    moving = np.array([position for _, position in window])
    assert np.linalg.norm(moving[-1] - moving[0]) > 0.02  # the first 0.6 s are the streamed move to the start
    steps = np.linalg.norm(np.diff(moving, axis=0), axis=1)
    assert steps.max() <= config.move_speed_m_s * config.period_s * 1.01
    assert int(np.sum(np.diff([t for t, _ in window]) > 3_000_000)) == 3  # the three late ticks were in it


def test_a_probe_left_on_the_skin_is_lifted_before_it_moves_to_the_start(kit, world_with) -> None:
    # The clinician taught the end point and left the probe pressing 2 mm into the skin, 30 mm from the start: the
    # arm lifts straight up to the hover height first, then crosses in the air (it never drags the probe).
    world = world_with(home_above_m=-0.002)
    world.advance(0.05)
    here = world.robot.read_state().tcp_pose.position.copy()
    assert world.last_contact.contact_force > 1.0
    start = here + np.array([0.03, 0.0, 0.002])  # on the surface, further along the scan line
    plan = ScanPlan.straight(start, start + np.array([0.01, 0.0, 0.0]))
    config = ControlConfig(safety=QUICK_RETRACT)
    robot = kit.FaultyRobot(world, kit.Faults())
    result = run_scan(robot, ConstantProfile(6.0, 1.0, 0.01), plan, config)
    assert result.status == "completed", result.safety_events
    targets = np.array([p.position for _, p in robot.servo_targets])
    crossing = np.abs(targets[:, 0] - here[0]) > 1e-4  # every target that has left the resting place sideways
    first_across = int(np.argmax(crossing))
    assert targets[first_across, 2] >= start[2] + config.hover_m - config.settle_tolerance_m - 1e-6
    assert np.all(np.abs(targets[:first_across, 1] - here[1]) < 1e-6)  # the lift is straight up


def test_a_robot_state_that_stops_updating_is_recorded_once_and_the_watchdog_ends_the_scan(
    kit, world, plan_for, tmp_path
) -> None:
    # Ticks without a new robot sample must not write rows stamped like the last one (the file refuses them, which
    # used to end the scan as a recorder failure); the stale-sensor watchdog is what stops it.
    from sonorepro.control import SafetyKind

    path = tmp_path / "scan.mcap"
    robot = kit.FaultyRobot(world, kit.Faults(stale_at_s=world.elapsed_s + 1.5))
    with RecordingWriter(path, {"kind": "scan", "patient": "P-TEST", "source": "sim"}) as writer:
        result = run_scan(robot, ConstantProfile(6.0, 2.0, 0.02), plan_for(world, 0.02), ControlConfig(), writer=writer)
    assert [e.kind for e in result.safety_events if e.stops] == [SafetyKind.STALE_SENSOR]
    assert result.stats["recording_failed"] == 0.0
    recording = read_recording(path)
    assert np.all(np.diff(recording.robot.t_ns) > 0)
    marks = {(e.data["phase"], e.data.get("stage")): e.t_ns for e in recording.events if e.kind == "phase"}
    t = recording.robot.t_ns
    servoed = (t >= marks[("approach", "descent")]) & (t < marks[("retract", None)])
    assert servoed.sum() < result.ticks  # the stale ticks wrote nothing
