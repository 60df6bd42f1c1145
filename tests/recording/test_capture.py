"""CaptureSession drains devices implementing the hardware Protocols into a recording: tiny in-test fakes for
the failure cases, and the real simulator (checked against an identical twin world) for the data path."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sonorepro.hardware.interfaces import (
    DeviceError,
    Pose,
    PoseSample,
    PoseTracker,
    UltrasoundFrame,
    UltrasoundSource,
    Wrench,
    WrenchSample,
    WrenchSensor,
)
from sonorepro.recording import RecordingWriter, read_recording
from sonorepro.recording.capture import CaptureError, CaptureSession


class _FakeDevice:
    """Produces samples from the wall clock at ``rate_hz`` since connect, keeping every one it handed out."""

    def __init__(self, rate_hz: float, *, stop_after: int | None = None, fail_on_drain: int | None = None) -> None:
        self._period_ns = int(1e9 / rate_hz)
        self._stop_after = stop_after
        self._fail_on_drain = fail_on_drain
        self._connected = False
        self._next = 0
        self._drains = 0
        self.produced: list = []

    def connect(self) -> None:
        self._connected = True
        self._t0 = time.monotonic_ns()

    def disconnect(self) -> None:
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def dropped(self) -> int:
        return 0

    def _make(self, i: int, t_ns: int):  # pragma: no cover - overridden
        raise NotImplementedError

    def drain(self) -> list:
        if not self._connected:
            raise DeviceError("fake device not connected")
        self._drains += 1
        if self._fail_on_drain is not None and self._drains >= self._fail_on_drain:
            raise DeviceError("serial port vanished")
        due = (time.monotonic_ns() - self._t0) // self._period_ns + 1
        if self._stop_after is not None:
            due = min(due, self._stop_after)
        fresh = [self._make(i, self._t0 + i * self._period_ns) for i in range(self._next, due)]
        self._next = max(self._next, due)
        self.produced += fresh
        return fresh

    def latest(self):
        return self.produced[-1] if self.produced else None


class FakeWrenchSensor(_FakeDevice):
    def __init__(self, *args, nan_at: int | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._nan_at = nan_at

    def _make(self, i: int, t_ns: int) -> WrenchSample:
        fz = np.nan if i == self._nan_at else -0.01 * i
        return WrenchSample(t_ns, Wrench(np.array([0.1, 0.2, fz]), np.array([0.0, 0.0, 0.001 * i]), "sensor"))


class FakeTracker(_FakeDevice):
    def _make(self, i: int, t_ns: int) -> PoseSample:
        return PoseSample(t_ns, Pose(np.array([0.001 * i, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0])), i % 5 != 0)


class FakeUltrasound(_FakeDevice):
    def _make(self, i: int, t_ns: int) -> UltrasoundFrame:
        return UltrasoundFrame(t_ns, np.full((16, 12), i % 256, dtype=np.uint8), (0.2, 0.25))


def test_fakes_implement_the_protocols() -> None:
    assert isinstance(FakeWrenchSensor(10), WrenchSensor)
    assert isinstance(FakeTracker(10), PoseTracker)
    assert isinstance(FakeUltrasound(10), UltrasoundSource)


def _wait_for(condition, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s  # fails instead of hanging; not a speed claim
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def test_threaded_capture_records_everything_the_devices_produced(tmp_path: Path, metadata) -> None:
    wrench, tracker, us = FakeWrenchSensor(1000), FakeTracker(120), FakeUltrasound(25)
    for device in (wrench, tracker, us):
        device.connect()
    path = tmp_path / "cap.mcap"
    with RecordingWriter(path, metadata) as writer:
        with CaptureSession(writer, wrench_sensor=wrench, tracker=tracker, ultrasound=us, poll_hz=200) as session:
            _wait_for(lambda: session.counts["images"] >= 3 and session.counts["wrench"] >= 150)
            assert session.running
        stats = session.stop()  # a second stop is harmless and gives the same totals
    rec = read_recording(path)
    assert stats.counts == {"wrench": len(wrench.produced), "pose": len(tracker.produced), "images": len(us.produced)}
    np.testing.assert_array_equal(rec.wrench.t_ns, [s.t_ns for s in wrench.produced])
    np.testing.assert_array_equal(rec.wrench.force, [s.wrench.force for s in wrench.produced])
    np.testing.assert_array_equal(rec.wrench.torque, [s.wrench.torque for s in wrench.produced])
    np.testing.assert_array_equal(rec.pose.valid, [s.valid for s in tracker.produced])
    np.testing.assert_array_equal(rec.pose.position, [s.pose.position for s in tracker.produced])
    np.testing.assert_array_equal(rec.images.frames, [f.image for f in us.produced])
    np.testing.assert_array_equal(rec.images.mm_per_pixel, [0.2, 0.25])
    assert stats.polls > 0


def test_device_failure_stops_capture_and_is_raised_with_its_stream(tmp_path: Path, metadata) -> None:
    wrench = FakeWrenchSensor(1000, fail_on_drain=4)
    wrench.connect()
    path = tmp_path / "fail.mcap"
    with RecordingWriter(path, metadata) as writer:
        session = CaptureSession(writer, wrench_sensor=wrench, poll_hz=100)
        session.start()
        _wait_for(lambda: session.error is not None)
        assert not session.running
        with pytest.raises(CaptureError, match="capturing wrench failed: DeviceError: serial port vanished") as info:
            session.stop()
        assert isinstance(info.value.__cause__, DeviceError)
        with pytest.raises(CaptureError):
            session.check()
    assert len(read_recording(path).wrench) == len(wrench.produced)  # everything before the failure is kept


def test_sensor_that_goes_silent_ends_the_capture(tmp_path: Path, metadata) -> None:
    wrench = FakeWrenchSensor(1000, stop_after=50)
    wrench.connect()
    with RecordingWriter(tmp_path / "silent.mcap", metadata) as writer:
        session = CaptureSession(writer, wrench_sensor=wrench, poll_hz=100, stale_after_s=0.2)
        session.start()
        _wait_for(lambda: session.error is not None)
        with pytest.raises(CaptureError, match="wrench sent nothing"):
            session.stop()
        assert session.counts["wrench"] == 50


def test_sample_the_writer_refuses_is_a_capture_error(tmp_path: Path, metadata) -> None:
    wrench = FakeWrenchSensor(1000, nan_at=0)
    wrench.connect()
    time.sleep(0.002)
    with RecordingWriter(tmp_path / "nan.mcap", metadata) as writer:
        session = CaptureSession(writer, wrench_sensor=wrench)
        with pytest.raises(CaptureError, match="NaN") as info:
            session.poll_once()
        assert isinstance(info.value.__cause__, ValueError)


def test_bad_session_arguments(tmp_path: Path, metadata) -> None:
    with RecordingWriter(tmp_path / "args.mcap", metadata) as writer:
        with pytest.raises(ValueError, match="at least one device"):
            CaptureSession(writer)
        with pytest.raises(ValueError, match="poll_hz"):
            CaptureSession(writer, wrench_sensor=FakeWrenchSensor(10), poll_hz=0)
        sensor = FakeWrenchSensor(10)
        sensor.connect()
        session = CaptureSession(writer, wrench_sensor=sensor)
        session.start()
        with pytest.raises(RuntimeError, match="already started"):
            session.start()
        session.stop()


def _sim_world(seed: int = 4):
    from sonorepro.hardware.simulator import SimWorld, patient_preset

    world = SimWorld(patient_preset("phantom-b"), seed=seed)
    for device in (world.robot, world.wrench_sensor, world.tracker, world.ultrasound):
        device.connect()
    return world


def test_simulated_devices_in_simulated_time_match_an_identical_twin(tmp_path: Path, metadata) -> None:
    world, twin = _sim_world(), _sim_world()
    path = tmp_path / "sim.mcap"
    with RecordingWriter(path, metadata) as writer:
        session = CaptureSession(
            writer,
            wrench_sensor=world.wrench_sensor,
            tracker=world.tracker,
            ultrasound=world.ultrasound,
            robot=world.robot,
        )
        for _ in range(15):
            world.advance(0.02)
            session.poll_once()
        stats = session.stop()
    expected_wrench: list[WrenchSample] = []
    expected_images: list[UltrasoundFrame] = []
    expected_poses: list[PoseSample] = []
    for _ in range(15):
        twin.advance(0.02)
        expected_wrench += twin.wrench_sensor.drain()
        expected_poses += twin.tracker.drain()
        expected_images += twin.ultrasound.drain()
    rec = read_recording(path)
    assert stats.counts["robot"] == 15  # one new state per poll
    np.testing.assert_array_equal(rec.wrench.t_ns, [s.t_ns for s in expected_wrench])
    np.testing.assert_array_equal(rec.wrench.force, [s.wrench.force for s in expected_wrench])
    np.testing.assert_array_equal(rec.pose.t_ns, [s.t_ns for s in expected_poses])
    np.testing.assert_array_equal(rec.pose.orientation, [s.pose.orientation for s in expected_poses])
    np.testing.assert_array_equal(rec.images.frames, [f.image for f in expected_images])
    assert set(rec.robot.mode.tolist()) <= {"idle", "running"}
    assert rec.robot.joint_positions.shape == (15, 6)
    assert np.all(np.diff(rec.robot.t_ns) == 20_000_000)
