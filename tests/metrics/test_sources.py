"""Reading the contact force and probe positions out of real recordings, whichever stream carries them."""

from __future__ import annotations

import numpy as np
import pytest

from sonorepro.learning.demonstration import load_demonstration
from sonorepro.metrics.errors import MetricsError, MissingImagesError
from sonorepro.metrics.sources import along_scan_mm, as_force_trace, image_source, probe_positions
from sonorepro.recording import RecordingWriter, read_recording

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # probe axis (tcp z) along -base z
T_NS = np.arange(0, 2_000_000_000, 10_000_000)
FORCE = 6.0 + np.sin(np.arange(T_NS.size) / 10.0)


def _write(path, *, robot: bool = False, wrench_frame: str | None = None, force_sign: str = "reaction"):
    metadata = {"kind": "scan", "patient": "sim-test", "source": "sim", "force_sign": force_sign}
    if wrench_frame is not None:
        metadata["wrench_frame"] = wrench_frame
    with RecordingWriter(path, metadata) as writer:
        for i, t in enumerate(T_NS):
            position = [0.35 + 1e-4 * i, -0.1, 0.04]
            if robot:  # the tissue pushes the probe up, +base z: along -tcp z
                writer.write_robot(int(t), position, DOWN, [0.0, 0.0, FORCE[i]], np.zeros(3), np.zeros(6), "running")
            if wrench_frame is not None:
                writer.write_wrench(int(t), [0.0, 0.0, -FORCE[i]], np.zeros(3), wrench_frame)
                writer.write_pose(int(t), position, DOWN, True)
    return read_recording(path)


def test_robot_stream_is_projected_on_the_probe_axis(tmp_path) -> None:
    trace = as_force_trace(_write(tmp_path / "robot.mcap", robot=True))
    np.testing.assert_allclose(trace.force_n, FORCE, atol=1e-9)
    np.testing.assert_allclose(trace.t_s, T_NS * 1e-9)


def test_reaction_wrench_is_negated_like_the_learning_importer(tmp_path) -> None:
    recording = _write(tmp_path / "demo.mcap", wrench_frame="sensor")
    trace = as_force_trace(recording)
    np.testing.assert_allclose(trace.force_n, FORCE, atol=1e-6)
    demo = load_demonstration(tmp_path / "demo.mcap")
    np.testing.assert_allclose(as_force_trace(demo).force_n, trace.force_n)


def test_wrench_in_another_frame_is_refused(tmp_path) -> None:
    with pytest.raises(MetricsError, match="probe frame"):
        as_force_trace(_write(tmp_path / "base.mcap", wrench_frame="base"))


def test_positions_along_the_scan(tmp_path) -> None:
    recording = _write(tmp_path / "robot.mcap", robot=True)
    t, position, orientation = probe_positions(recording)
    at = along_scan_mm(t, position, orientation, 0.0, t[-1], np.array([0.0, 1.0]))
    np.testing.assert_allclose(at, [0.0, 10.0], atol=1e-9)  # 0.1 mm per 10 ms sample


def test_no_frames_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(MissingImagesError, match="no ultrasound frames"):
        image_source(_write(tmp_path / "robot.mcap", robot=True), "scan")
