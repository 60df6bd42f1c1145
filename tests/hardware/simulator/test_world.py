"""SimWorld: one clock for every device, whole 1 ms substeps, determinism, hand-held versus robot-held probe."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.hardware.simulator.world import SIM_START_NS, SUBSTEP_NS, SimWorld


def test_time_moves_in_whole_substeps_and_only_forward(world):
    assert world.now_ns() == SIM_START_NS
    world.advance(0.0105)
    assert world.now_ns() == SIM_START_NS + 10 * SUBSTEP_NS  # the half substep waits for the next call
    world.advance_to(world.now_ns() - 5 * SUBSTEP_NS)  # the past: nothing happens
    assert world.now_ns() == SIM_START_NS + 10 * SUBSTEP_NS
    with pytest.raises(ValueError, match=">= 0"):
        world.advance(-0.1)


def test_every_device_stamps_from_the_one_clock(world, pose_at):
    for device in (world.wrench_sensor, world.tracker, world.ultrasound):
        device.connect()
    world.robot.connect()
    world.hold_probe(pose_at([0.37, -0.1, world.patient.surface_z - 0.002]))
    world.advance(0.3)
    stamps = [s.t_ns for s in world.wrench_sensor.drain()]
    stamps += [s.t_ns for s in world.tracker.drain()]
    stamps += [f.t_ns for f in world.ultrasound.drain()]
    assert min(stamps) > SIM_START_NS
    assert max(stamps) == world.now_ns()
    assert all((t - SIM_START_NS) % SUBSTEP_NS == 0 for t in stamps)  # each sample at a physics step
    assert world.robot.read_state().t_ns == world.now_ns()


def test_same_seeds_give_the_same_streams_and_another_device_seed_other_noise(phantom_c):
    def run(device_seed):
        world = SimWorld(phantom_c, seed=5, device_seed=device_seed)
        world.wrench_sensor.connect()
        world.tracker.connect()
        world.advance(0.2)
        wrench = np.array([s.wrench.force for s in world.wrench_sensor.drain()])
        poses = np.array([s.pose.position for s in world.tracker.drain()])
        return wrench, poses

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.allclose(a[0], c[0])


def test_hand_held_probe_loads_the_probe_sensor_not_the_robot(world, pose_at):
    world.wrench_sensor.connect()
    world.robot.connect()
    world.robot.zero_force_sensor()
    start = np.asarray(world.patient.scan_start)
    world.hold_probe(pose_at([start[0], start[1], world.patient.surface_z - 0.004]))
    world.advance(0.2)
    assert world.probe_held_by_hand
    assert world.last_contact.in_contact
    assert -world.wrench_sensor.latest().wrench.force[2] > 5.0
    assert np.linalg.norm(world.robot.read_state().tcp_wrench.force) < 1.5  # only its noise and drift
    world.attach_probe_to_robot()
    world.advance(0.01)
    assert not world.last_contact.in_contact  # the robot's probe hangs 5 cm above the scan start
    np.testing.assert_allclose(world.probe_pose.position, world.robot.tcp_pose.position)


def test_hand_velocity_is_the_difference_of_successive_poses(world, pose_at):
    for i in range(20):
        world.hold_probe(pose_at([0.36 + 0.01 * 0.001 * i, -0.1, 0.08]))
        world.advance(0.001)
    np.testing.assert_allclose(world.probe_velocity, [0.01, 0.0, 0.0], atol=1e-9)


def test_hold_probe_refuses_a_bad_pose(world, pose_at):
    with pytest.raises(ValueError, match="unit quaternion"):
        world.hold_probe(pose_at([0.36, -0.1, 0.08], [0.0, 2.0, 0.0, 0.0]))
