"""HEX 12 parser and driver: the real parser against byte streams, the real driver against a pseudo-terminal."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import struct
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sonorepro.hardware.drivers.hex12 import FRAME_BYTES, Hex12Parser, Hex12Plausibility, Hex12Sensor, encode_frame
from sonorepro.hardware.interfaces import DeviceError, DeviceNotConnectedError, WrenchSample

WAIT_S = 10.0  # generous upper bound for data to cross the pty on a loaded machine (not a timing assertion)


def sensor_frames(n: int, seed: int = 0) -> list[bytes]:
    """``n`` frames of a live sensor: noisy forces (N) and torques (N·mm), a slowly warming temperature (°C).

    Frame ``i`` carries ``i`` exactly in its Fx (as ``i * 1e-3`` N, exact in float32 for small i), so a test can
    tell which frames came through.
    """
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        force = [i * 2.0**-10, 0.5 * math.sin(i / 30) + rng.normal(0, 0.02), -5.0 - 3.0 * math.sin(i / 50)]
        torque = list(rng.normal([30.0, -20.0, 5.0], 0.4))
        frames.append(encode_frame(force, torque, 31.0 + i * 1e-4))
    return frames


def frame_index(values: tuple[float, ...] | WrenchSample) -> int:
    fx = values.wrench.force[0] if isinstance(values, WrenchSample) else values[0]
    return round(fx * 2.0**10)


def feed_in_chunks(parser: Hex12Parser, data: bytes, chunk: int) -> list[tuple[float, ...]]:
    out = []
    for start in range(0, len(data), chunk):
        out += parser.feed(data[start : start + chunk])
    return out


# Parser ----------------------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    start=st.integers(0, FRAME_BYTES - 1),
    lost_at=st.integers(20 * FRAME_BYTES, 100 * FRAME_BYTES),
    chunk=st.integers(1, 300),
)
def test_parser_recovers_every_frame_but_the_one_that_lost_a_byte(start: int, lost_at: int, chunk: int) -> None:
    frames = sensor_frames(140)
    stream = b"".join(frames)
    damaged = stream[start:lost_at] + stream[lost_at + 1 :]
    parser = Hex12Parser()
    got = [frame_index(v) for v in feed_in_chunks(parser, damaged, chunk)]
    broken = lost_at // FRAME_BYTES
    first = -(-start // FRAME_BYTES)  # a frame cut by opening the port mid-frame is not a frame
    assert got == [i for i in range(first, 140) if i != broken]
    assert parser.lost_frames == 1
    assert parser.resyncs == 1


def test_parser_values_are_the_encoded_float32() -> None:
    frames = sensor_frames(20)
    out = Hex12Parser().feed(b"".join(frames))
    assert out == [struct.unpack("<7f", f) for f in frames]


def test_parser_waits_for_a_partial_frame() -> None:
    frames = sensor_frames(30)
    parser = Hex12Parser()
    head = b"".join(frames[:20]) + frames[20][:11]
    assert [frame_index(v) for v in parser.feed(head)] == list(range(20))
    assert [frame_index(v) for v in parser.feed(frames[20][11:] + b"".join(frames[21:]))] == list(range(20, 30))
    assert parser.lost_frames == 0


def test_parser_skips_a_burst_of_garbage_and_keeps_the_frames_around_it() -> None:
    frames = sensor_frames(80)
    garbage = np.random.default_rng(3).integers(0, 256, 45, dtype=np.uint8).tobytes()
    stream = b"".join(frames[:40]) + garbage + b"".join(frames[40:])
    parser = Hex12Parser()
    assert [frame_index(v) for v in parser.feed(stream)] == list(range(80))
    assert parser.resyncs == 1


def test_parser_rejects_frames_that_cannot_come_from_the_sensor() -> None:
    rules = Hex12Plausibility()
    good = struct.unpack("<7f", sensor_frames(1)[0])
    assert rules.plausible(good)
    assert not rules.plausible((*good[:6], float("nan")))
    assert not rules.plausible((1e9, *good[1:]))
    assert not rules.plausible((*good[:6], 400.0))  # no sensor runs at 400 °C
    assert not rules.consistent(good, (*good[:6], good[6] + 5.0))  # temperature cannot jump in 1 ms


def test_plausibility_limits_are_validated() -> None:
    with pytest.raises(ValueError, match="temperature_range_c"):
        Hex12Plausibility(temperature_range_c=(50.0, 10.0))
    with pytest.raises(ValueError, match="frames_to_lock"):
        Hex12Plausibility(frames_to_lock=1)


# Driver on a pseudo-terminal -------------------------------------------------------------------------------------


class PtyWriter:
    """The sensor's side of a pseudo-terminal: writes byte chunks at about 1 kHz frames from a thread."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        self.port = os.ttyname(slave)
        os.close(slave)  # pyserial opens the slave by name; the master alone keeps the pty alive
        self._thread: threading.Thread | None = None

    def stream(self, chunks: list[bytes]) -> None:
        def run() -> None:
            for chunk in chunks:
                os.write(self.master, chunk)
                time.sleep(len(chunk) / FRAME_BYTES * 1e-3)

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def join(self) -> None:
        if self._thread is not None:
            self._thread.join()

    def vanish(self) -> None:
        os.close(self.master)


@pytest.fixture
def pty() -> Iterator[PtyWriter]:
    writer = PtyWriter()
    yield writer
    writer.join()
    with contextlib.suppress(OSError):  # the test may have closed it (port vanished)
        os.close(writer.master)


def drain_until(sensor: Hex12Sensor, n: int) -> list[WrenchSample]:
    samples: list[WrenchSample] = []
    deadline = time.monotonic() + WAIT_S
    while len(samples) < n and time.monotonic() < deadline:
        samples += sensor.drain()
        time.sleep(0.005)
    return samples


def chunks_of(data: bytes, size: int) -> list[bytes]:
    return [data[i : i + size] for i in range(0, len(data), size)]


def test_sensor_streams_frames_with_a_partial_frame_and_a_lost_byte(pty: PtyWriter) -> None:
    frames = sensor_frames(600)
    stream = b"".join(frames)
    lost_at = 300 * FRAME_BYTES + 9  # inside frame 300
    # Opened mid-frame (13 bytes of frame 0 missing), frames split across writes, one byte lost on the line.
    damaged = stream[13:lost_at] + stream[lost_at + 1 :]
    with Hex12Sensor(pty.port) as sensor:
        assert sensor.connected
        pty.stream(chunks_of(damaged, 5 * FRAME_BYTES + 3))
        samples = drain_until(sensor, 598)
        assert [frame_index(s) for s in samples] == [i for i in range(1, 600) if i != 300]
        assert sensor.dropped == 1
        assert sensor.resyncs == 1
        first = samples[0].wrench
        assert first.frame == "sensor"
        expected = struct.unpack("<7f", frames[1])
        np.testing.assert_allclose(first.force, expected[0:3])
        np.testing.assert_allclose(first.torque, np.array(expected[3:6]) * 1e-3)  # N·mm -> N·m
        stamps = [s.t_ns for s in samples]
        assert all(b > a for a, b in itertools.pairwise(stamps))
        assert sensor.latest() == samples[-1]


def test_sensor_buffer_is_bounded_and_counts_overflow(pty: PtyWriter) -> None:
    frames = sensor_frames(300)
    with Hex12Sensor(pty.port, buffer_size=100) as sensor:
        pty.stream(chunks_of(b"".join(frames), 10 * FRAME_BYTES))
        pty.join()
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            latest = sensor.latest()
            if latest is not None and frame_index(latest) == 299:
                break
            time.sleep(0.005)
        samples = sensor.drain()
        assert [frame_index(s) for s in samples] == list(range(200, 300))
        assert sensor.dropped == 200


def test_port_vanishing_is_surfaced_and_disconnects(pty: PtyWriter) -> None:
    sensor = Hex12Sensor(pty.port)
    sensor.connect()
    try:
        pty.stream(chunks_of(b"".join(sensor_frames(50)), FRAME_BYTES))
        pty.join()
        assert [frame_index(s) for s in drain_until(sensor, 50)] == list(range(50))
        pty.vanish()
        deadline = time.monotonic() + WAIT_S
        while sensor.connected and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not sensor.connected
        with pytest.raises(DeviceError, match="serial port lost"):
            sensor.drain()
        with pytest.raises(DeviceError, match="serial port lost"):
            sensor.latest()
    finally:
        sensor.disconnect()
    with pytest.raises(DeviceNotConnectedError):
        sensor.drain()


def test_missing_port_says_what_to_check(tmp_path: os.PathLike[str]) -> None:
    sensor = Hex12Sensor(os.path.join(tmp_path, "ttyUSB9"))
    with pytest.raises(DeviceError, match=r"serial port .* Check that the sensor is plugged in"):
        sensor.connect()
    assert not sensor.connected
