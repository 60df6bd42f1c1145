"""Crash safety: a recorder killed with SIGKILL, and files cut at arbitrary bytes, come back as closed recordings
holding exactly a prefix of what was written, at least everything the writer had reported durable."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sonorepro.recording import (
    RecordingError,
    RecordingWriter,
    find_unfinished,
    read_recording,
    recover_all,
    recover_recording,
)

CHILD = Path(__file__).with_name("crash_child.py")


def _kill_child_mid_recording(out: Path, interval_s: float, kill_after: int) -> tuple[list[list[float]], float]:
    """Run the child until it reports ``kill_after`` written wrench samples, SIGKILL it, and return its reports
    ``[written_wrench, written_images, durable_wrench, durable_images, monotonic_time]`` and the kill time."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    child = subprocess.Popen(
        [sys.executable, str(CHILD), str(out), str(interval_s)], stdout=subprocess.PIPE, text=True, env=env
    )
    reports: list[list[float]] = []
    try:
        assert child.stdout is not None
        deadline = time.monotonic() + 60.0  # only to fail instead of hanging
        for line in child.stdout:
            fields = line.split()
            reports.append([int(fields[1]), int(fields[2]), int(fields[4]), int(fields[5]), float(fields[7])])
            if reports[-1][0] >= kill_after:
                break
            assert time.monotonic() < deadline, "the child recorder made no progress"
        killed_at = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        if child.stdout is not None:
            child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    return reports, killed_at


def _check_prefix(rec, n_wrench: int) -> None:
    i = np.arange(n_wrench, dtype=float)
    np.testing.assert_array_equal(rec.wrench.t_ns, 1_000_000 * (np.arange(n_wrench) + 1))
    np.testing.assert_array_equal(rec.wrench.force, np.column_stack([i, -i, i / 1000.0]))


def test_sigkill_mid_recording_recovers_everything_reported_durable(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    interval = 1.0
    reports, killed_at = _kill_child_mid_recording(out, interval, kill_after=4000)
    written_w, written_i, durable_w, durable_i, _ = reports[-1]

    assert (tmp_path / "killed.mcap.partial").exists()
    assert find_unfinished(tmp_path) == [out]
    with pytest.raises(RecordingError, match=r"never closed|unfinished"):
        read_recording(out)

    report = recover_recording(out)
    assert report.status == "recovered"
    rec = read_recording(out)
    assert rec.recovered
    assert rec.metadata["recovered"] == "true"
    assert rec.metadata["patient"] == "CRASH-01"
    n = len(rec.wrench)
    # 4 s of writing with a 1 s interval: the writer must have fsynced on its own (no events were written).
    assert durable_w > 0
    assert durable_w <= n <= written_w
    _check_prefix(rec, n)
    assert durable_i <= len(rec.images) <= written_i
    # Everything handed over more than the interval (plus 1.5 s of slack for a loaded machine) before the kill
    # survived. The monotonic clock is system-wide, so the child's report times compare with the kill time.
    old_enough = [r[0] for r in reports if r[4] <= killed_at - interval - 1.5]
    assert old_enough
    assert n >= max(old_enough)
    assert float(rec.metadata["valid_duration_s"]) == pytest.approx(rec.duration_s, abs=1e-6)
    assert report.valid_duration_s == pytest.approx(rec.duration_s, abs=1e-6)
    assert report.messages["/wrench"] == n
    print(f"kept {n} of {written_w} wrench samples written before the kill ({(written_w - n) / 1000:.3f} s lost)")

    assert find_unfinished(tmp_path) == []
    assert not (tmp_path / "killed.mcap.partial").exists()
    assert recover_recording(out).status == "already_closed"


@pytest.fixture
def chunky_recording(tmp_path: Path, metadata, make_streams, write_all):
    """A closed recording with many small chunks, and what went into it."""
    written = make_streams(seconds=0.4, seed=3)
    path = tmp_path / "source.mcap"
    with RecordingWriter(path, metadata, chunk_bytes=2048) as writer:
        write_all(writer, written)
    return path, written


def _assert_prefix_of(rec, written) -> None:
    n = len(rec.wrench)
    np.testing.assert_array_equal(rec.wrench.t_ns, written.wrench_t[:n])
    np.testing.assert_array_equal(rec.wrench.force, written.force[:n])
    k = len(rec.pose)
    np.testing.assert_array_equal(rec.pose.orientation, written.orientation[:k])
    np.testing.assert_array_equal(rec.pose.valid, written.valid[:k])
    f = len(rec.images)
    np.testing.assert_array_equal(rec.images.frames.reshape(f, 32, 40), written.frames[:f])
    r = len(rec.robot)
    np.testing.assert_array_equal(rec.robot.joint_positions, written.robot_values[:r, 13:19])
    c = len(rec.control)
    np.testing.assert_array_equal(rec.control.target_force, written.control_values[:c, 1])


def test_file_cut_at_random_bytes_recovers_a_prefix(tmp_path: Path, chunky_recording) -> None:
    source, written = chunky_recording
    data = source.read_bytes()
    rng = np.random.default_rng(7)
    kept: list[int] = []
    refusals: list[str] = []
    for offset in sorted(rng.integers(1, len(data), 40).tolist()):
        cut = tmp_path / f"cut-{offset}.mcap"
        cut.write_bytes(data[:offset])
        try:
            report = recover_recording(cut)
        except RecordingError as exc:
            refusals.append(str(exc))
            continue
        rec = read_recording(cut)
        _assert_prefix_of(rec, written)
        assert report.status in ("recovered", "already_closed")
        kept.append(len(rec.wrench))
    # Only cuts inside the first few hundred bytes (magic, header, metadata) leave nothing to recover.
    assert len(refusals) < 5
    assert all("not an MCAP" in r or "no sonorepro metadata" in r or "not a sonorepro" in r for r in refusals)
    assert kept == sorted(kept)  # a longer file never recovers less
    assert kept[-1] > 0


def test_garbage_tail_after_valid_chunks_is_dropped(tmp_path: Path, chunky_recording) -> None:
    source, written = chunky_recording
    data = source.read_bytes()
    broken = tmp_path / "garbage.mcap"
    rng = np.random.default_rng(1)
    broken.write_bytes(data[: len(data) // 2] + rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    report = recover_recording(broken)
    assert report.status == "recovered"
    assert report.damage
    _assert_prefix_of(read_recording(broken), written)


def test_corrupted_chunk_fails_its_crc_and_ends_the_valid_prefix(tmp_path: Path, chunky_recording) -> None:
    from mcap.reader import make_reader

    source, written = chunky_recording
    with source.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    data = bytearray(source.read_bytes())
    data[middle.chunk_start_offset + middle.chunk_length - 10] ^= 0xFF  # inside the chunk's compressed records
    broken = tmp_path / "flipped.mcap"
    broken.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged"):
        read_recording(broken)
    assert recover_recording(broken).status == "recovered"
    rec = read_recording(broken)
    _assert_prefix_of(rec, written)
    assert rec.end_ns is not None
    assert rec.end_ns < middle.message_start_time


def test_recover_all_skips_live_writers_and_closed_files(tmp_path: Path, metadata, chunky_recording) -> None:
    source, written = chunky_recording
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(source.read_bytes()[: source.stat().st_size // 2])
    (tmp_path / "crashed.mcap.partial").write_text("{}")  # the marker a crashed writer leaves
    (tmp_path / "torn-no-marker.mcap").write_bytes(source.read_bytes()[:3000])
    (tmp_path / "gone.mcap.partial").write_text("{}")  # crash before the file was created
    (tmp_path / "crashed.mcap.recovering").write_bytes(b"half a recovery")
    shutil.copy(source, tmp_path / "fine.mcap")

    with RecordingWriter(tmp_path / "live.mcap", metadata) as live:
        live.write_wrench(1, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], "sensor")
        live.flush()
        unfinished = find_unfinished(tmp_path)
        assert tmp_path / "live.mcap" not in unfinished
        with pytest.raises(RecordingError, match="still being written"):
            recover_recording(tmp_path / "live.mcap")
        reports = {r.path.name: r for r in recover_all(tmp_path)}
        assert set(reports) == {"crashed.mcap", "torn-no-marker.mcap", "gone.mcap"}
        assert reports["gone.mcap"].status == "nothing_written"
        assert reports["crashed.mcap"].status == "recovered"
        assert reports["torn-no-marker.mcap"].status == "recovered"
        assert not (tmp_path / "crashed.mcap.recovering").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["crashed.mcap", "torn-no-marker.mcap", "fine.mcap", "live.mcap", "source.mcap"]
    )
    for name in ("crashed.mcap", "torn-no-marker.mcap"):
        rec = read_recording(tmp_path / name)
        assert rec.recovered
        _assert_prefix_of(rec, written)
    assert not read_recording(tmp_path / "fine.mcap").recovered
    assert find_unfinished(tmp_path) == []


def test_recover_all_reports_unrecoverable_files_and_goes_on(tmp_path: Path, chunky_recording) -> None:
    source, _ = chunky_recording
    (tmp_path / "noise.mcap").write_bytes(b"\x00" * 100)
    (tmp_path / "noise.mcap.partial").write_text("{}")
    half = tmp_path / "half.mcap"
    half.write_bytes(source.read_bytes()[: source.stat().st_size // 2])
    reports = {r.path.name: r for r in recover_all(tmp_path)}
    assert reports["noise.mcap"].status == "failed"
    assert "not an MCAP" in (reports["noise.mcap"].error or "")
    assert reports["half.mcap"].status == "recovered"
    assert (tmp_path / "noise.mcap.partial").exists()  # left for an operator


def test_a_crash_during_recovery_leaves_the_original_intact(tmp_path: Path, chunky_recording) -> None:
    source, written = chunky_recording
    crashed = tmp_path / "c.mcap"
    cut = source.read_bytes()[: source.stat().st_size // 2]
    crashed.write_bytes(cut)
    (tmp_path / "c.mcap.recovering").write_bytes(b"torn temp file")  # what a killed recovery leaves
    assert crashed.read_bytes() == cut
    recover_all(tmp_path)
    _assert_prefix_of(read_recording(crashed), written)


def test_full_disk_ends_the_recording_with_a_clear_error_and_a_recoverable_file(tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    child = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("full_disk_child.py")), str(out), "300000"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert child.returncode == 0, child.stderr
    lines = dict(line.split(" ", 1) for line in child.stdout.splitlines() if " " in line)
    assert "could not write" in lines["error"]
    assert "close refused" in child.stdout  # close() says so too, and leaves the marker
    assert (tmp_path / "full.mcap.partial").exists()
    assert find_unfinished(tmp_path) == [out]
    report = recover_recording(out)
    assert report.status == "recovered"
    rec = read_recording(out)
    durable = int(lines["durable"])
    assert durable > 0
    assert len(rec.wrench) >= durable
    np.testing.assert_array_equal(rec.wrench.force[:, 0], np.arange(len(rec.wrench), dtype=float))


def test_recursive_search_finds_crashed_files_in_per_scan_folders(tmp_path: Path, chunky_recording) -> None:
    source, written = chunky_recording
    scan_dir = tmp_path / "scans" / "0b5e"
    scan_dir.mkdir(parents=True)
    crashed = scan_dir / "scan.mcap"
    crashed.write_bytes(source.read_bytes()[: source.stat().st_size // 3])
    (scan_dir / "scan.mcap.partial").write_text("{}")
    assert find_unfinished(tmp_path / "scans") == []
    assert find_unfinished(tmp_path / "scans", recursive=True) == [crashed]
    [report] = recover_all(tmp_path / "scans", recursive=True)
    assert report.status == "recovered"
    _assert_prefix_of(read_recording(crashed), written)
