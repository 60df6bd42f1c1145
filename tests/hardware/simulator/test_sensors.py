"""Simulated F/T sensor, tracker and ultrasound: rates, noise, conventions, dropouts, buffers, faults."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.hardware.interfaces import (
    DeviceNotConnectedError,
    PoseTracker,
    UltrasoundSource,
    WrenchSensor,
)
from sonorepro.hardware.simulator.faults import Disconnect, FaultPlan, Window
from sonorepro.hardware.simulator.sensors import TrackerConfig, WrenchSensorConfig
from sonorepro.hardware.simulator.world import SimWorld, WorldConfig


def test_simulated_sensors_implement_their_protocols(world):
    assert isinstance(world.wrench_sensor, WrenchSensor)
    assert isinstance(world.tracker, PoseTracker)
    assert isinstance(world.ultrasound, UltrasoundSource)


def test_wrench_sensor_streams_at_1_khz_in_the_probe_frame_with_the_reaction_sign(world, pose_at):
    sensor = world.wrench_sensor
    sensor.connect()
    surface = world.patient.surface_z
    start = np.asarray(world.patient.scan_start)
    world.hold_probe(pose_at([start[0], start[1], surface - 0.003]))  # 3 mm into phantom-c: about 5 N
    world.advance(0.5)
    samples = sensor.drain()
    t = np.array([s.t_ns for s in samples])
    assert len(samples) == 500
    np.testing.assert_array_equal(np.diff(t), 1_000_000)
    assert {s.wrench.frame for s in samples} == {"sensor"}
    force = np.array([s.wrench.force for s in samples])
    expected = world.tissue.static_force(0.003, 0.0)
    # Reaction convention (HEX 12 on the CoLeCT probe): z along the probe axis, negative while pressing.
    # The remaining offset is the sensor's small bias (ground truth available from the simulation).
    assert force[:, 2].mean() == pytest.approx(-expected + sensor.bias[2], abs=0.02)
    assert force[:, 2].mean() == pytest.approx(-expected, abs=0.25)
    assert force[:, 2].std() == pytest.approx(WrenchSensorConfig().force_sd_n, rel=0.15)
    assert sensor.latest() is samples[-1]
    assert sensor.drain() == []


def test_wrench_buffer_is_bounded_and_counts_what_it_dropped(phantom_c):
    world = SimWorld(phantom_c, config=WorldConfig(wrench_sensor=WrenchSensorConfig(capacity=100)))
    sensor = world.wrench_sensor
    sensor.connect()
    world.advance(0.25)
    samples = sensor.drain()
    assert len(samples) == 100
    assert sensor.dropped == 150
    assert samples[-1].t_ns == world.now_ns()  # the oldest ones went, the newest stayed


def test_tracker_rate_noise_and_frame(world, pose_at):
    tracker = world.tracker
    tracker.connect()
    truth = pose_at([0.4, -0.1, 0.06])
    world.hold_probe(truth)
    world.advance(2.0)
    samples = [s for s in tracker.drain() if s.valid]
    t = np.array([s.t_ns for s in samples])
    assert np.all(np.diff(t) > 0)
    rate = (len(samples) - 1) / ((t[-1] - t[0]) / 1e9)
    assert 110.0 <= rate <= 121.0  # ~120 Hz minus the odd random dropout
    positions = np.array([s.pose.position for s in samples])
    assert positions.std(axis=0) == pytest.approx([0.0002] * 3, rel=0.2)
    np.testing.assert_allclose(positions.mean(axis=0), truth.position, atol=5e-5)


def test_tracker_dropouts_repeat_the_last_good_pose_as_invalid(phantom_c, pose_at):
    faults = FaultPlan(tracker_dropouts=(Window(0.30, 0.40),))
    world = SimWorld(phantom_c, faults=faults, config=WorldConfig(tracker=TrackerConfig(dropout_start_probability=0.0)))
    tracker = world.tracker
    tracker.connect()
    for i in range(600):
        world.hold_probe(pose_at([0.36 + 0.0001 * i, -0.1, 0.06]))  # moving, so an invented pose would show
        world.advance(0.001)
    samples = tracker.drain()
    elapsed = np.array([(s.t_ns - world.start_ns) / 1e9 for s in samples])
    lost = np.array([not s.valid for s in samples])
    np.testing.assert_array_equal(lost, (elapsed >= 0.30) & (elapsed < 0.40))
    first_lost = int(np.flatnonzero(lost)[0])
    last_good = samples[first_lost - 1].pose
    for s in samples[first_lost : first_lost + int(lost.sum())]:
        assert s.pose is last_good
    assert samples[-1].pose.position[0] > last_good.position[0] + 0.01  # tracking resumed on the moving probe


def test_random_tracker_dropouts_come_in_bursts(phantom_c):
    config = WorldConfig(tracker=TrackerConfig(dropout_start_probability=0.02, dropout_mean_samples=10.0))
    world = SimWorld(phantom_c, config=config, seed=4)
    world.tracker.connect()
    world.advance(10.0)
    valid = np.array([s.valid for s in world.tracker.drain()])
    fraction_lost = 1.0 - valid.mean()
    starts = np.count_nonzero(valid[:-1] & ~valid[1:])
    assert 0.05 < fraction_lost < 0.3
    assert fraction_lost * len(valid) / starts == pytest.approx(10.0, rel=0.35)  # mean burst length


def test_ultrasound_frames_at_25_fps_only_while_connected(world, pose_at):
    us = world.ultrasound
    start = np.asarray(world.patient.scan_start)
    world.hold_probe(pose_at([start[0], start[1], world.patient.surface_z - 0.003]))
    world.advance(0.1)
    assert us.frames_rendered == 0  # nothing is rendered for a scanner nobody listens to
    us.connect()
    world.advance(0.4)
    frames = us.drain()
    assert len(frames) == 8 or len(frames) == 10  # capacity 8 of the 10 frames in 0.4 s
    t = np.array([f.t_ns for f in frames])
    np.testing.assert_array_equal(np.diff(t), 40_000_000)
    assert us.dropped == us.frames_rendered - len(frames)
    frame = frames[-1]
    assert frame.image.dtype == np.uint8
    assert frame.image.shape == (256, 256)
    assert frame.mm_per_pixel == us.mm_per_pixel
    world.hold_probe(pose_at([start[0], start[1], world.patient.surface_z + 0.02]))  # lift into free air
    world.advance(0.2)
    in_air = us.drain()[-1].image
    assert in_air.mean() < 0.5 * frame.image.mean()


def test_planned_frame_drops_are_counted(phantom_c):
    faults = FaultPlan(dropped_image_windows=(Window(0.0, 0.2),))
    world = SimWorld(phantom_c, faults=faults)
    world.ultrasound.connect()
    world.advance(0.4)
    frames = world.ultrasound.drain()
    assert len(frames) == 5
    assert world.ultrasound.dropped == 5
    assert all((f.t_ns - world.start_ns) / 1e9 >= 0.2 for f in frames)


@pytest.mark.parametrize("device", ["wrench_sensor", "tracker", "ultrasound"])
def test_a_disconnect_fault_ends_the_stream_until_reconnected(phantom_c, device):
    world = SimWorld(phantom_c, faults=FaultPlan(disconnects=(Disconnect(device, 0.1),)))
    sensor = getattr(world, device)
    sensor.connect()
    world.advance(0.2)
    assert not sensor.connected
    with pytest.raises(DeviceNotConnectedError, match="connection lost"):
        sensor.drain()
    sensor.connect()
    world.advance(0.1)
    assert sensor.connected
    assert sensor.drain()


def test_fault_plan_rejects_bad_values():
    with pytest.raises(ValueError, match="unknown device"):
        Disconnect("printer", 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="end after it starts"):
        Window(2.0, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        FaultPlan(protective_stops_at_s=(-1.0,))
    with pytest.raises(ValueError, match="image_drop_probability"):
        FaultPlan(image_drop_probability=1.5)


def test_in_real_time_sensors_catch_up_with_the_wall_clock_when_read(phantom_c):
    import time

    world = SimWorld(phantom_c, realtime=True)
    world.wrench_sensor.connect()
    before = time.monotonic_ns()
    time.sleep(0.02)
    samples = world.wrench_sensor.drain()  # no loop drove the world: reading it steps the physics up to now
    assert samples
    assert samples[-1].t_ns >= before
    assert samples[-1].t_ns <= time.monotonic_ns()
    np.testing.assert_array_equal(np.diff([s.t_ns for s in samples]), 1_000_000)


def test_in_real_time_frames_render_on_the_scanners_thread_stamped_when_captured(phantom_c, pose_at):
    import threading
    import time

    world = SimWorld(phantom_c, realtime=True)
    us = world.ultrasound
    start = np.asarray(phantom_c.scan_start)
    world.hold_probe(pose_at([start[0], start[1], phantom_c.surface_z - 0.003]))  # pressing on the skin
    us.connect()
    rendered_on: list[str] = []
    render = us.renderer.render

    def spy(*args, **kwargs):
        rendered_on.append(threading.current_thread().name)
        return render(*args, **kwargs)

    us.renderer.render = spy  # type: ignore[method-assign]
    frames = []
    deadline = time.monotonic() + 30.0
    while len(frames) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
        world.sync()  # what the control loop's reads do: the physics captures frames, never renders them
        frames += us.drain()
    us.disconnect()
    assert len(frames) >= 5
    assert set(rendered_on) == {"sim-ultrasound"}
    # Stamped at capture, on the 25 fps grid (a frame due while the previous one still renders is lost).
    steps = np.diff([f.t_ns for f in frames])
    assert np.all(steps > 0)
    np.testing.assert_array_equal(steps % 40_000_000, 0)
    assert frames[-1].image.mean() > 5  # in contact: tissue, not the noise of air
    assert not any(t.name == "sim-ultrasound" for t in threading.enumerate())  # stopped on disconnect
