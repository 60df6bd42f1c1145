"""The safety supervisor on its own: each rule, fed states built by hand, fires exactly its event."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sonorepro.control import SafetyConfig, SafetyEvent, SafetyKind, SafetySupervisor
from sonorepro.control.reference import normal_orientation
from sonorepro.hardware.interfaces import Pose, RobotMode, RobotState, Wrench

PERIOD = 0.002
TICK = 2_000_000
DOWN = normal_orientation([1.0, 0.0, 0.0])


def _state(t_ns: int, contact_n: float, *, position=(0.35, -0.1, 0.04), mode=RobotMode.RUNNING, noise: float = 0.0):
    # The wrench on the TCP in base: the patient pushes the probe up (+z) with the contact force.
    force = np.array([noise, 0.0, contact_n])
    return RobotState(
        t_ns, Pose(np.array(position, float), DOWN), Wrench(force, np.zeros(3), "base"), np.zeros(6), mode
    )


def _feed(supervisor: SafetySupervisor, forces, *, start_ns: int = 0, scanning: bool = True, positions=None):
    """Feed one state per tick; return the first event with its tick index."""
    rng = np.random.default_rng(0)
    for i, force in enumerate(forces):
        t = start_ns + i * TICK
        position = (0.35, -0.1, 0.04) if positions is None else positions[i]
        state = _state(t, force, position=position, noise=float(rng.normal(0.0, 0.05)))
        event = supervisor.check_state(t, state, force, scanning=scanning)
        if event is not None:
            return i, event
    return None, None


def test_quiet_scan_raises_nothing() -> None:
    supervisor = SafetySupervisor(SafetyConfig(), PERIOD)
    forces = 6.0 + 0.2 * np.sin(np.arange(2000) * 0.01)
    assert _feed(supervisor, forces) == (None, None)
    assert supervisor.max_contact_force_n == pytest.approx(6.2, abs=0.01)


def test_force_limit_fires_on_the_first_tick_above_it() -> None:
    supervisor = SafetySupervisor(SafetyConfig(force_rate_limit_n_s=1e6), PERIOD)
    forces = np.concatenate([np.linspace(6.0, 34.0, 600), [35.5, 36.0]])
    index, event = _feed(supervisor, forces)
    assert event.kind is SafetyKind.FORCE_LIMIT
    assert index == 600
    assert event.values["force_n"] > 35.0
    assert event.stops


def test_force_rate_fires_on_a_fast_rise_but_not_on_noise() -> None:
    supervisor = SafetySupervisor(SafetyConfig(), PERIOD)
    noisy = 6.0 + np.random.default_rng(1).normal(0.0, 0.25, 1000)  # the UR F/T's noise level
    assert _feed(supervisor, noisy) == (None, None)
    fast = np.concatenate([noisy, 6.0 + 400.0 * PERIOD * np.arange(1, 40)])  # 400 N/s
    _, event = _feed(SafetySupervisor(SafetyConfig(), PERIOD), fast)
    assert event.kind is SafetyKind.FORCE_RATE
    assert event.values["rate_n_s"] > 250.0


def test_contact_loss_needs_the_configured_duration() -> None:
    config = SafetyConfig(contact_loss_s=0.1)
    forces = np.concatenate([np.full(100, 6.0), np.full(200, 0.1)])
    index, event = _feed(SafetySupervisor(config, PERIOD), forces)
    assert event.kind is SafetyKind.CONTACT_LOSS
    assert index == 100 + 50  # 0.1 s = 50 ticks after the force dropped
    assert _feed(SafetySupervisor(config, PERIOD), forces, scanning=False) == (None, None)  # approach: no contact yet


def test_speed_and_workspace_are_checked_on_measurements() -> None:
    fast = [(0.35 + 0.0002 * i, -0.1, 0.04) for i in range(100)]  # 100 mm/s
    _, event = _feed(SafetySupervisor(SafetyConfig(), PERIOD), np.full(100, 6.0), positions=fast)
    assert event.kind is SafetyKind.SPEED
    box = SafetyConfig(workspace_min_m=(0.0, -0.5, 0.0), workspace_max_m=(0.36, 0.5, 0.5))
    slow = [(0.35 + 0.00002 * i, -0.1, 0.04) for i in range(1000)]  # 10 mm/s, leaves the box at x = 0.36
    index, event = _feed(SafetySupervisor(box, PERIOD), np.full(1000, 6.0), positions=slow)
    assert event.kind is SafetyKind.WORKSPACE
    assert index == 501


def test_commands_are_checked_before_they_are_sent() -> None:
    supervisor = SafetySupervisor(SafetyConfig(workspace_max_m=(0.4, 1.0, 1.0)), PERIOD)
    inside = Pose(np.array([0.39, 0.0, 0.1]), DOWN)
    assert supervisor.check_command(0, inside, np.array([0.01, 0.0, 0.0])) is None
    assert supervisor.check_command(0, inside, np.array([0.07, 0.0, 0.0])).kind is SafetyKind.SPEED
    outside = Pose(np.array([0.41, 0.0, 0.1]), DOWN)
    assert supervisor.check_command(0, outside, np.zeros(3)).kind is SafetyKind.WORKSPACE
    nan = Pose(np.array([math.nan, 0.0, 0.1]), DOWN)
    assert supervisor.check_command(0, nan, np.zeros(3)).kind is SafetyKind.MODEL_FAULT


def test_stale_and_frozen_readings() -> None:
    supervisor = SafetySupervisor(SafetyConfig(), PERIOD)
    state = _state(0, 6.0)
    assert supervisor.check_state(0, state, 6.0, scanning=True) is None
    event = supervisor.check_state(25_000_000, state, 6.0, scanning=True)  # the same state 25 ms later
    assert event.kind is SafetyKind.STALE_SENSOR

    supervisor = SafetySupervisor(SafetyConfig(frozen_sensor_s=0.1), PERIOD)
    frozen_at = None
    for i in range(100):
        t = i * TICK
        force = 6.0 + 0.01 * min(i, 20)  # changes for 20 ticks, then repeats bit for bit with fresh stamps
        event = supervisor.check_state(t, _state(t, force), force, scanning=True)
        if event is not None:
            frozen_at = i
            break
    assert event.kind is SafetyKind.FROZEN_SENSOR
    assert frozen_at == 20 + 50


def test_robot_modes_stop_the_scan() -> None:
    for mode, kind in [
        (RobotMode.PROTECTIVE_STOP, SafetyKind.PROTECTIVE_STOP),
        (RobotMode.EMERGENCY_STOP, SafetyKind.EMERGENCY_STOP),
        (RobotMode.DISCONNECTED, SafetyKind.DEVICE_FAULT),
    ]:
        event = SafetySupervisor(SafetyConfig(), PERIOD).check_state(0, _state(0, 6.0, mode=mode), 6.0, scanning=True)
        assert event.kind is kind


def test_missed_deadlines_stop_after_the_configured_run() -> None:
    supervisor = SafetySupervisor(SafetyConfig(max_consecutive_missed=3), PERIOD)
    starts = [0, TICK, 2 * TICK, 5 * TICK, 6 * TICK, 9 * TICK, 12 * TICK, 15 * TICK]
    events = [supervisor.check_timing(t) for t in starts]
    # late ticks: 5 (one, then a good one resets), 9, 12, 15 -> the third in a row stops
    assert [e is not None for e in events] == [False] * 7 + [True]
    assert events[-1].kind is SafetyKind.MISSED_DEADLINES
    assert supervisor.missed_deadlines == 4


def test_target_is_clamped_slewed_and_faults_stop() -> None:
    supervisor = SafetySupervisor(SafetyConfig(target_cap_n=20.0, model_fault_margin_n=5.0), PERIOD)
    supervisor.reset_target(20.0)
    first = supervisor.clamp_target(0, 22.0)
    assert first.target_n == 20.0
    assert first.event.kind is SafetyKind.TARGET_CLAMPED
    assert not first.event.stops
    assert supervisor.clamp_target(TICK, 23.0).event is None  # the warning is given once
    for bad in (math.nan, math.inf, 25.5, -21.0):
        decision = supervisor.clamp_target(2 * TICK, bad)
        assert decision.event.kind is SafetyKind.MODEL_FAULT
        assert decision.event.stops
        assert decision.target_n == 20.0  # the last good target, never the bad one
    supervisor.reset_target(5.0)
    slewed = [supervisor.clamp_target(i * TICK, 15.0).target_n for i in range(1, 4)]
    assert slewed == pytest.approx([5.12, 5.24, 5.36])  # 60 N/s at 500 Hz


def test_a_target_below_the_floor_is_raised_to_it_not_faulted() -> None:
    supervisor = SafetySupervisor(SafetyConfig(target_floor_n=2.0), PERIOD)
    supervisor.reset_target(2.0)
    decision = supervisor.clamp_target(0, -4.0)  # a KMP undershooting after a compression
    assert decision.target_n == 2.0
    assert decision.event.kind is SafetyKind.TARGET_CLAMPED
    assert supervisor.clamp_target(TICK, 0.5, floor_n=0.0).target_n == pytest.approx(2.0 - 0.12)  # approach: no floor


def test_a_non_finite_value_is_recorded_as_null() -> None:
    # The recording and the server store events as JSON, which has no NaN: the value becomes null, the message
    # still names it.
    event = SafetyEvent(1, SafetyKind.MODEL_FAULT, "model output nan N", {"target_n": math.nan, "cap_n": 30.0})
    record = event.as_record()
    assert record["values"] == {"target_n": None, "cap_n": 30.0}
    assert json.loads(json.dumps(record, allow_nan=False)) == record
