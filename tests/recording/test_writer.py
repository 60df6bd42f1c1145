"""The writer refuses bad input with errors that say what to fix, and keeps its durability promises."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sonorepro.recording import RecordingError, RecordingWriter, read_recording

Z3 = [0.0, 0.0, 0.0]
Q = [1.0, 0.0, 0.0, 0.0]


@pytest.fixture
def writer(tmp_path: Path, metadata):
    w = RecordingWriter(tmp_path / "w.mcap", metadata)
    yield w
    w.close()


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda w: w.write_wrench(1, [0.0, np.nan, 1.0], Z3, "sensor"), ValueError, "NaN"),
        (lambda w: w.write_wrench(1, [0.0, 1.0], Z3, "sensor"), ValueError, r"force of shape \(3,\)"),
        (lambda w: w.write_wrench(1, Z3, [[0.0, 0.0, 0.0]], "sensor"), ValueError, r"torque of shape \(3,\)"),
        (lambda w: w.write_wrench(1.5, Z3, Z3, "sensor"), TypeError, "int of nanoseconds"),
        (lambda w: w.write_wrench(-1, Z3, Z3, "sensor"), ValueError, "outside"),
        (lambda w: w.write_wrench(1, Z3, Z3, ""), ValueError, "frame must be a non-empty string"),
        (lambda w: w.write_wrench(1, ["a", "b", "c"], Z3, "sensor"), TypeError, "force must be 3 numbers"),
        (lambda w: w.write_pose(1, Z3, [1.0, 1.0, 0.0, 0.0], True), ValueError, "unit quaternion"),
        (lambda w: w.write_pose(1, [np.inf, 0.0, 0.0], Q, True), ValueError, "NaN or infinity"),
        (lambda w: w.write_pose(1, Z3, Q, 1), TypeError, "valid must be a bool"),
        (lambda w: w.write_image(1, np.zeros((4, 4), np.float32), (0.1, 0.1)), ValueError, "uint8"),
        (lambda w: w.write_image(1, np.zeros((4, 4, 3), np.uint8), (0.1, 0.1)), ValueError, r"\(rows, cols\)"),
        (lambda w: w.write_image(1, [[0, 1]], (0.1, 0.1)), TypeError, "numpy array"),
        (lambda w: w.write_image(1, np.zeros((4, 4), np.uint8), (0.1, 0.0)), ValueError, "positive"),
        (lambda w: w.write_robot(1, Z3, Q, Z3, Z3, np.zeros(5), "running"), ValueError, r"joint_positions of shape"),
        (lambda w: w.write_robot(1, Z3, Q, Z3, Z3, np.zeros(6), ""), ValueError, "mode"),
        (
            lambda w: w.write_control(
                1,
                contact_force=1.0,
                target_force=2.0,
                target_std=-1.0,
                progress=0.5,
                commanded_position=Z3,
                commanded_orientation_wxyz=Q,
            ),
            ValueError,
            "target_std must be >= 0",
        ),
        (
            lambda w: w.write_control(
                1,
                contact_force=float("nan"),
                target_force=2.0,
                target_std=1.0,
                progress=0.5,
                commanded_position=Z3,
                commanded_orientation_wxyz=Q,
            ),
            ValueError,
            "contact_force is nan",
        ),
        (lambda w: w.write_event(1, "safety", {"force": float("nan")}), ValueError, "NaN"),
        (lambda w: w.write_event(1, "safety", {"obj": object()}), TypeError, "not JSON-serialisable"),
        (lambda w: w.write_event(1, "", {}), ValueError, "kind"),
        (lambda w: w.write_wrench(1, Z3, Z3, "sen\x00sor"), ValueError, "NUL"),
        (lambda w: w.write_robot(1, Z3, Q, Z3, Z3, np.zeros(6), "\ud800"), ValueError, "not valid Unicode"),
    ],
)
def test_bad_sample_is_refused_and_nothing_is_written(writer, call, error, match) -> None:
    with pytest.raises(error, match=match):
        call(writer)
    assert sum(writer.counts.values()) == 0


def test_time_must_increase_within_a_stream_but_not_across(writer) -> None:
    writer.write_wrench(100, Z3, Z3, "sensor")
    writer.write_pose(50, Z3, Q, True)  # another stream may be behind
    with pytest.raises(ValueError, match="not after the previous sample"):
        writer.write_wrench(100, Z3, Z3, "sensor")
    with pytest.raises(ValueError, match="not after the previous sample"):
        writer.write_wrench(99, Z3, Z3, "sensor")
    writer.write_event(7, "a", {})
    writer.write_event(7, "b", {})  # events may share a time stamp
    with pytest.raises(ValueError, match="not after"):
        writer.write_event(6, "c", {})
    assert writer.counts["/wrench"] == 1


def test_one_wrench_frame_and_one_image_format_per_recording(writer) -> None:
    writer.write_wrench(1, Z3, Z3, "sensor")
    with pytest.raises(ValueError, match="one wrench frame"):
        writer.write_wrench(2, Z3, Z3, "base")
    writer.write_image(1, np.zeros((8, 6), np.uint8), (0.1, 0.2))
    with pytest.raises(ValueError, match="imaging depth changes"):
        writer.write_image(2, np.zeros((8, 7), np.uint8), (0.1, 0.2))
    with pytest.raises(ValueError, match="imaging depth changes"):
        writer.write_image(3, np.zeros((8, 6), np.uint8), (0.1, 0.3))


def test_robot_mode_accepts_enum_members(tmp_path: Path, metadata) -> None:
    from enum import Enum

    class Mode(Enum):
        RUNNING = "running"

    path = tmp_path / "r.mcap"
    with RecordingWriter(path, metadata) as w:
        w.write_robot(1, Z3, Q, Z3, Z3, np.zeros(6), Mode.RUNNING)
    assert read_recording(path).robot.mode.tolist() == ["running"]


@pytest.mark.parametrize(
    ("metadata", "match"),
    [
        ({"patient": "P1"}, "kind"),
        ({"kind": "trial", "patient": "P1"}, "kind"),
        ({"kind": "scan"}, "patient"),
        ({"kind": "scan", "patient": "P1", "bmi": 24.0}, "str to str"),
        ({"kind": "scan", "patient": "P1", "recovered": "true"}, "written by sonorepro.recording"),
    ],
)
def test_bad_metadata_is_refused_before_any_file_exists(tmp_path: Path, metadata, match) -> None:
    with pytest.raises(ValueError, match=match):
        RecordingWriter(tmp_path / "m.mcap", metadata)
    assert list(tmp_path.iterdir()) == []


def test_existing_file_is_never_overwritten(tmp_path: Path, metadata) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="already exists"):
        RecordingWriter(path, metadata)
    assert path.read_bytes() == b"precious"
    with pytest.raises(RecordingError, match="does not exist"):
        RecordingWriter(tmp_path / "missing" / "x.mcap", metadata)


def test_write_after_close_is_refused(tmp_path: Path, metadata) -> None:
    w = RecordingWriter(tmp_path / "c.mcap", metadata)
    w.close()
    w.close()  # twice is fine
    with pytest.raises(RecordingError, match="is closed"):
        w.write_wrench(1, Z3, Z3, "sensor")
    with pytest.raises(RecordingError, match="is closed"):
        w.write_event(1, "late", {})
    assert not (tmp_path / "c.mcap.partial").exists()


def test_marker_exists_exactly_while_open(tmp_path: Path, metadata) -> None:
    path = tmp_path / "m.mcap"
    with RecordingWriter(path, metadata):
        assert (tmp_path / "m.mcap.partial").exists()
    assert not (tmp_path / "m.mcap.partial").exists()


def test_metadata_is_on_disk_before_any_sample(tmp_path: Path, metadata) -> None:
    path = tmp_path / "early.mcap"
    with RecordingWriter(path, metadata):
        rec = read_recording(path, allow_unfinished=True)
        assert rec.metadata["patient"] == metadata["patient"]
        assert rec.metadata["kind"] == metadata["kind"]
        assert "created_utc" in rec.metadata


def test_event_is_durable_when_write_event_returns(tmp_path: Path, metadata) -> None:
    path = tmp_path / "ev.mcap"
    with RecordingWriter(path, metadata, fsync_interval_s=3600.0) as w:
        w.write_wrench(1, Z3, Z3, "sensor")
        w.write_event(2, "contact_lost", {"force_n": 0.1})
        assert w.durable_counts["/events"] == 1
        assert w.durable_counts["/wrench"] == 1
        rec = read_recording(path, allow_unfinished=True)
        assert [e.kind for e in rec.events] == ["contact_lost"]
        assert len(rec.wrench) == 1


def test_idle_writer_still_syncs_within_the_interval(tmp_path: Path, metadata) -> None:
    path = tmp_path / "idle.mcap"
    with RecordingWriter(path, metadata, fsync_interval_s=0.05) as w:
        w.write_wrench(1, Z3, Z3, "sensor")
        deadline = time.monotonic() + 10.0  # a generous bound for a loaded machine, not a speed claim
        while w.durable_counts["/wrench"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert w.durable_counts["/wrench"] == 1
        assert len(read_recording(path, allow_unfinished=True).wrench) == 1


def test_exception_inside_with_block_closes_the_file_and_says_why(tmp_path: Path, metadata) -> None:
    path = tmp_path / "err.mcap"

    def record_until_the_sensor_fails() -> None:
        with RecordingWriter(path, metadata) as w:
            w.write_wrench(5, Z3, Z3, "sensor")
            raise RuntimeError("sensor unplugged")

    with pytest.raises(RuntimeError, match="sensor unplugged"):
        record_until_the_sensor_fails()
    rec = read_recording(path)
    assert rec.events[-1].kind == "recording_error"
    assert "sensor unplugged" in rec.events[-1].data["error"]
    assert rec.events[-1].t_ns == 5


def test_numpy_values_in_event_data_are_stored_as_json(tmp_path: Path, metadata) -> None:
    path = tmp_path / "np.mcap"
    with RecordingWriter(path, metadata) as w:
        w.write_event(1, "site", {"at_mm": np.float64(12.5), "n": np.int64(3), "xyz": np.arange(3)})
    assert read_recording(path).events[0].data == {"at_mm": 12.5, "n": 3, "xyz": [0, 1, 2]}


def test_concurrent_writers_on_one_recording(tmp_path: Path, metadata) -> None:
    import threading

    path = tmp_path / "threads.mcap"
    with RecordingWriter(path, metadata) as w:

        def wrench() -> None:
            for i in range(2000):
                w.write_wrench(i + 1, [0.0, 0.0, float(i)], Z3, "sensor")

        def events() -> None:
            for i in range(50):
                w.write_event(i, "tick", {"i": i})

        threads = [threading.Thread(target=wrench), threading.Thread(target=events)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.wrench.force[:, 2], np.arange(2000.0))
    assert [e.data["i"] for e in rec.events] == list(range(50))
