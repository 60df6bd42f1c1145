"""Every safety rule triggered on purpose during a scan on the simulator: the scan stops with exactly that event,
records it, sends nothing to the robot after it, and ends retracted off the patient (or, in a robot safety stop,
left where it stopped with a final state saying an operator must act)."""

from __future__ import annotations

import math
import threading
from typing import Any, ClassVar

import numpy as np
import pytest

from sonorepro.control import ConstantProfile, ControlConfig, SafetyConfig, SafetyKind, StepProfile, run_scan
from sonorepro.hardware.interfaces import RobotMode
from sonorepro.hardware.simulator.faults import Disconnect, FaultPlan

FAULT_AT_S = 1.5  # world time: about half a second into the scan (see conftest.HOME_ABOVE_M)


def _config(**safety: Any) -> ControlConfig:
    """Default gains and limits with a short retract (10 mm)."""
    return ControlConfig(safety=SafetyConfig(retract_distance_m=0.01, **safety))


def _profile(force_n: float = 6.0) -> ConstantProfile:
    return ConstantProfile(force_n, 2.0, 0.02)


def _scan(kit, world, plan, profile, config: ControlConfig | None = None, faults=None, **kwargs: Any):
    robot = kit.FaultyRobot(world, faults or kit.Faults())
    recorder = kit.MemoryRecorder()
    result = run_scan(robot, profile, plan, config or _config(), writer=recorder, **kwargs)
    return result, recorder, robot


def _assert_stopped_by(kind: SafetyKind, result, recorder, robot, world, *, retracted: bool = True) -> None:
    stops = [e for e in result.safety_events if e.stops]
    assert [e.kind for e in stops] == [kind]
    event = stops[0]
    phases = [(t, d["phase"]) for t, k, d in recorder.events if k == "phase"]
    assert ("scan" in [p for _, p in phases]) or kind is SafetyKind.NO_CONTACT
    recorded = [d for _, k, d in recorder.events if k == "safety" and d["stops"]]
    assert [d["kind"] for d in recorded] == [kind.value]
    assert recorded[0]["message"]
    # After the stop only the retract reaches the robot: straight up the probe axis, away from the patient.
    _assert_only_retract_after(event.t_ns, robot)
    # The measured force never went above the hard limit: the stop came first.
    assert result.max_contact_force_n <= ControlConfig().safety.force_limit_n
    if retracted:
        assert result.final_state == "retracted"
        assert not world.last_contact.in_contact  # the probe is off the patient
    assert result.status == ("aborted" if kind is SafetyKind.OPERATOR_ABORT else "failed")


def _assert_only_retract_after(stop_ns: int, robot) -> None:
    before = [p for t, p in robot.servo_targets if t <= stop_ns]
    after = np.array([p.position for t, p in robot.servo_targets if t > stop_ns])
    if len(after) == 0:
        return
    assert before, "servo targets after the stop but none before it"
    # The probe points down (base -z): a retract changes z only, and only upward, step by step.
    assert np.ptp(after[:, :2], axis=0) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert np.all(np.diff(after[:, 2]) >= -1e-12)
    assert after[0, 2] >= before[-1].position[2] - 1e-3  # no step back down towards the patient either


def test_force_limit(kit, world, plan_for) -> None:
    # The patient pushes back (a reading 32 N above the contact) mid-scan.
    faults = kit.Faults(push_at_s=FAULT_AT_S, push_n=32.0)
    result, _recorder, robot = _scan(kit, world, plan_for(world, 0.02), _profile(), faults=faults)
    stops = [e for e in result.safety_events if e.stops]
    assert [e.kind for e in stops] == [SafetyKind.FORCE_LIMIT]
    assert stops[0].values["force_n"] > 35.0
    _assert_only_retract_after(stops[0].t_ns, robot)
    assert result.final_state == "retracted"
    assert not world.last_contact.in_contact
    assert world.last_contact.contact_force < 35.0


def test_force_rate(kit, world, plan_for) -> None:
    # The patient tenses and pushes back, building up at 400 N/s: the rate trips long before the hard limit.
    faults = kit.Faults(push_at_s=FAULT_AT_S, push_n=25.0, push_rate_n_s=400.0)
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), _profile(), faults=faults)
    _assert_stopped_by(SafetyKind.FORCE_RATE, result, recorder, robot, world)
    assert result.safety_events[0].values["contact_force_n"] < 20.0


def test_an_unramped_step_let_through_is_stopped_by_the_speed_limit(kit, world, plan_for) -> None:
    # Without the target slew limit a 5 -> 25 N jump makes the admittance lunge into the patient.
    config = _config(target_rate_limit_n_s=5000.0)
    profile = StepProfile(5.0, 25.0, 2.0, 0.02, (kit.Pause(0.8, 1.8, 0.008, 25.0),), ramp_s=0.0)
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), profile, config)
    _assert_stopped_by(SafetyKind.SPEED, result, recorder, robot, world)


def test_workspace(kit, world, plan_for) -> None:
    start = np.asarray(world.patient.scan_start)
    result, recorder, robot = _scan(
        kit,
        world,
        plan_for(world, 0.02),
        _profile(),
        _config(workspace_min_m=(-1.0, -1.0, -0.5), workspace_max_m=(float(start[0]) + 0.01, 1.0, 1.0)),
    )
    _assert_stopped_by(SafetyKind.WORKSPACE, result, recorder, robot, world)
    assert max(p.position[0] for _, p in robot.servo_targets) <= start[0] + 0.01


def test_speed(kit, world) -> None:
    from sonorepro.control import ScanPlan

    start = np.asarray(world.patient.scan_start)
    plan = ScanPlan.straight(start, start + np.array([0.04, 0.0, 0.0]), speed_m_s=0.02)
    # The approach (15 mm/s) is allowed; the streamed moves keep under the limit.
    config = ControlConfig(
        move_speed_m_s=0.015,
        safety=SafetyConfig(retract_distance_m=0.01, retract_speed_m_s=0.015, speed_limit_m_s=0.018),
    )
    result, recorder, robot = _scan(kit, world, plan, _profile(), config)
    _assert_stopped_by(SafetyKind.SPEED, result, recorder, robot, world)


@pytest.mark.parametrize(
    ("faults", "kind"),
    [
        ({"freeze_at_s": FAULT_AT_S}, SafetyKind.FROZEN_SENSOR),
        ({"stale_at_s": FAULT_AT_S}, SafetyKind.STALE_SENSOR),
        ({"late_ticks_at_s": FAULT_AT_S}, SafetyKind.MISSED_DEADLINES),
    ],
)
def test_sensor_and_timing_watchdogs(kit, world, plan_for, faults, kind) -> None:
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), _profile(), faults=kit.Faults(**faults))
    if kind is SafetyKind.MISSED_DEADLINES:
        _assert_stopped_by(kind, result, recorder, robot, world)
        return
    # A sensor that no longer updates cannot confirm the retract: the arm is sent up the full distance, and the
    # final state says it could not confirm the probe is clear (a stale state never shows the arrival; a frozen
    # wrench still shows the contact it froze with).
    _assert_stopped_by(kind, result, recorder, robot, world, retracted=False)
    assert result.final_state.startswith("retracted, unconfirmed")
    if kind is SafetyKind.STALE_SENSOR:
        assert [e.kind for e in result.safety_events if not e.stops] == [SafetyKind.DEVICE_FAULT]
    assert not world.last_contact.in_contact  # the ground truth: the probe did leave the patient


def test_contact_loss(kit, world, plan_for) -> None:
    # Without the target floor, a model that asks for almost nothing mid-scan lifts the probe off the patient.
    profile = kit.ScriptedProfile(6.0, 0.5, 0.2, duration_s=2.0, length_m=0.02)
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), profile, _config(target_floor_n=0.0))
    _assert_stopped_by(SafetyKind.CONTACT_LOSS, result, recorder, robot, world)


def test_the_target_floor_keeps_the_probe_coupled(kit, world, plan_for) -> None:
    profile = kit.ScriptedProfile(6.0, 0.5, 0.2, duration_s=2.0, length_m=0.02)
    result, recorder, _ = _scan(kit, world, plan_for(world, 0.02), profile)
    assert result.status == "completed"
    assert [e.kind for e in result.safety_events] == [SafetyKind.TARGET_CLAMPED]
    assert recorder.column("target_force")[recorder.before_retract()][-100:] == pytest.approx(2.0)


def test_no_contact_on_approach(kit, world) -> None:
    from sonorepro.control import ScanPlan

    start = np.asarray(world.patient.scan_start) + np.array([0.0, 0.0, 0.03])  # start point set above the patient
    plan = ScanPlan.straight(start, start + np.array([0.02, 0.0, 0.0]))
    result, recorder, robot = _scan(
        kit, world, plan, _profile(), ControlConfig(approach_timeout_s=0.5, safety=_config().safety)
    )
    _assert_stopped_by(SafetyKind.NO_CONTACT, result, recorder, robot, world)


def test_protective_stop_from_the_robot(kit, world_with, plan_for) -> None:
    world = world_with(FaultPlan(protective_stops_at_s=(FAULT_AT_S,)))
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), _profile())
    _assert_stopped_by(SafetyKind.PROTECTIVE_STOP, result, recorder, robot, world, retracted=False)
    # Never cleared by software: the robot is still stopped and the final state says who must act.
    assert world.robot.mode is RobotMode.PROTECTIVE_STOP
    assert "operator" in result.final_state


def test_disconnect_mid_scan_reconnects_to_retract(kit, world_with, plan_for) -> None:
    world = world_with(FaultPlan(disconnects=(Disconnect("robot", FAULT_AT_S),)))
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), _profile())
    _assert_stopped_by(SafetyKind.DEVICE_FAULT, result, recorder, robot, world)


def test_operator_abort_from_another_thread_is_seen_within_one_tick(kit, world, plan_for) -> None:
    abort = threading.Event()

    class AbortingRecorder(kit.MemoryRecorder):
        rows_at: ClassVar[dict[str, int]] = {}  # rows written when each phase began (one recorder per test)

        def write_event(self, t_ns: int, kind: str, data: Any) -> None:
            super().write_event(t_ns, kind, data)
            if kind == "phase":
                self.rows_at.setdefault(data["phase"], len(self.control))

        def write_control(self, t_ns: int, **values: Any) -> None:
            super().write_control(t_ns, **values)
            if "scan" in self.rows_at and len(self.control) - self.rows_at["scan"] == 300:  # mid-scan: press
                presser = threading.Thread(target=abort.set)
                presser.start()
                presser.join()

    robot = kit.FaultyRobot(world, kit.Faults())
    recorder = AbortingRecorder()
    result = run_scan(robot, _profile(), plan_for(world, 0.02), _config(), writer=recorder, abort=abort)
    _assert_stopped_by(SafetyKind.OPERATOR_ABORT, result, recorder, robot, world)
    assert recorder.rows_at["retract"] - recorder.rows_at["scan"] == 300
    # the very next tick stopped: no further scan command, only the retract (recorded too)
    assert result.status == "aborted"


def test_nan_model_output_never_reaches_the_robot(kit, world, plan_for) -> None:
    profile = kit.ScriptedProfile(6.0, 0.5, math.nan, duration_s=2.0, length_m=0.02)
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), profile)
    _assert_stopped_by(SafetyKind.MODEL_FAULT, result, recorder, robot, world)
    assert np.all(np.isfinite(recorder.column("target_force")))
    # The faulty tick sent nothing: one servo target per recorded tick before the stop (the move to the start
    # included: it is recorded too).
    first_tick_ns = recorder.control[0]["t_ns"]
    stop_ns = next(e.t_ns for e in result.safety_events if e.stops)
    sent = [t for t, _ in robot.servo_targets if t >= first_tick_ns]
    assert len([t for t in sent if t < stop_ns]) == len([row for row in recorder.control if row["t_ns"] < stop_ns])
    assert len([t for t in sent if t == stop_ns]) <= 1  # at the stop's instant only the retract's first target


def test_runaway_model_output_stops(kit, world, plan_for) -> None:
    profile = kit.ScriptedProfile(6.0, 0.5, 80.0, duration_s=2.0, length_m=0.02)
    result, recorder, robot = _scan(kit, world, plan_for(world, 0.02), profile)
    _assert_stopped_by(SafetyKind.MODEL_FAULT, result, recorder, robot, world)
    assert recorder.column("target_force").max() < 6.5


def test_target_slightly_beyond_the_cap_is_clamped_and_the_scan_goes_on(kit, world, plan_for) -> None:
    config = _config(target_cap_n=12.0)
    profile = kit.ScriptedProfile(6.0, 0.5, 14.0, duration_s=2.0, length_m=0.02)
    result, recorder, _ = _scan(kit, world, plan_for(world, 0.02), profile, config)
    assert result.status == "completed"
    assert [e.kind for e in result.safety_events] == [SafetyKind.TARGET_CLAMPED]
    assert recorder.column("target_force").max() == pytest.approx(12.0)
    assert result.final_state == "retracted"


def test_a_retract_that_ends_still_reading_contact_is_unconfirmed(kit, world, plan_for) -> None:
    # The force reading freezes at the start of the retract (about 6 N of contact): the retract keeps its bounded
    # distance and, since the sensor cannot show the probe is clear, the final state does not claim it is.
    faults = kit.Faults()
    robot = kit.FaultyRobot(world, faults)

    class FreezeOnRetract(kit.MemoryRecorder):
        def write_event(self, t_ns: int, kind: str, data: Any) -> None:
            super().write_event(t_ns, kind, data)
            if kind == "phase" and data["phase"] == "retract":
                faults.freeze_at_s = world.elapsed_s

    recorder = FreezeOnRetract()
    result = run_scan(robot, _profile(), plan_for(world, 0.02), _config(), writer=recorder)

    assert result.status == "completed"
    assert result.final_state.startswith("retracted, unconfirmed: the force sensor still reads")
    assert "check the probe is off the patient" in result.final_state
    done = [d for _, k, d in recorder.events if k == "phase" and d["phase"] == "done"]
    assert done[0]["contact_force_n"] > ControlConfig().safety.contact_loss_n
    retract_start = robot.stop_calls[-2]
    lifted = np.array([p.position for t, p in robot.servo_targets if t >= retract_start])
    assert lifted[-1, 2] - lifted[0, 2] == pytest.approx(0.01, abs=1e-6)  # the full distance, and no more
    assert not world.last_contact.in_contact  # the ground truth: the probe did leave the patient
