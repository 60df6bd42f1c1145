"""WITTENSTEIN/Resense HEX 12 force/torque sensor over a serial port (pyserial).

The sensor streams 28-byte frames of 7 little-endian float32 at about 1 kHz and 2,000,000 baud: Fx Fy Fz (N),
Mx My Mz (N·mm) and the sensor temperature (°C). There is no sync byte, so the frame boundary is found, and found
again after a lost byte, by plausibility (``Hex12Parser``, limits in ``Hex12Plausibility``):

- a frame is *plausible* when all seven values are finite, every |F| <= ``force_limit_n``, every
  |M| <= ``torque_limit_nmm`` and the temperature lies in ``temperature_range_c``;
- two frames ``n`` frames apart are *consistent* when no force changed by more than ``n * max_force_step_n``, no
  torque by more than ``n * max_torque_step_nmm`` and the temperature by no more than ``n * max_temperature_step_c``
  (the sensor is sampled every millisecond: a temperature cannot jump, a hand-held force cannot either);
- a *lock window* at a byte offset is ``frames_to_lock`` consecutive frames there, each plausible and consistent
  with the one before.

First lock (no frame seen yet): every offset 0..27 is tried and, of those whose window holds, the one whose 7th
value varies least over the window is taken. A reading at a wrong offset that is not a multiple of 4 bytes puts a
mantissa byte where a float's exponent belongs and fails the window almost surely; a reading shifted by whole
floats rotates the channels, and the temperature, the smoothest channel, tells the true rotation.

Re-lock (after a frame that is not plausible or not consistent with the previous one, e.g. a lost byte): the search
restarts at that frame's first byte and takes the first offset whose window holds *and* whose first frame is
consistent with the last good frame across the gap. A channel rotation would have to match all seven channels to
the last good frame at once, so continuity, not order of discovery, decides. After a gap longer than
``max_relock_gap_frames`` the last good frame says nothing any more and the first-lock rule applies.

The bytes skipped while re-locking are counted as lost frames (rounded up to whole frames); the bytes skipped
before the first lock (the port opened mid-frame) are not. The wrench is reported in the frame ``"sensor"`` as the
sensor measures it (reaction convention: force z negative while pressing, docs/CONVENTIONS.md), torque in N·m.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonorepro.hardware.drivers._streams import StreamingDevice
from sonorepro.hardware.interfaces import DeviceError, Wrench, WrenchSample

FRAME_BYTES = 28
"""Bytes in one HEX 12 frame: 7 little-endian float32."""

DEFAULT_BAUDRATE = 2_000_000
_FRAME = struct.Struct("<7f")
Frame = tuple[float, ...]
"""One frame's 7 values: Fx Fy Fz (N), Mx My Mz (N·mm), temperature (°C)."""


@dataclass(frozen=True, slots=True)
class Hex12Plausibility:
    """The limits that tell a real frame from bytes read at the wrong offset (see the module docstring).

    The force and torque limits are well above the 25 N measuring range so that an overload is still reported
    (and stopped by the caller) rather than taken for corruption. Steps are per frame (1 ms at 1 kHz).
    """

    force_limit_n: float = 200.0
    torque_limit_nmm: float = 5000.0
    temperature_range_c: tuple[float, float] = (-10.0, 85.0)
    max_force_step_n: float = 10.0
    max_torque_step_nmm: float = 200.0
    max_temperature_step_c: float = 0.5
    frames_to_lock: int = 8
    max_relock_gap_frames: int = 200

    def __post_init__(self) -> None:
        low, high = self.temperature_range_c
        if not low < high:
            raise ValueError(f"temperature_range_c must be (low, high) with low < high, got {self.temperature_range_c}")
        limits = (
            self.force_limit_n,
            self.torque_limit_nmm,
            self.max_force_step_n,
            self.max_torque_step_nmm,
            self.max_temperature_step_c,
        )
        if min(limits) <= 0:
            raise ValueError(f"HEX 12 plausibility limits and steps must be positive, got {limits}")
        if self.frames_to_lock < 2:
            raise ValueError(f"frames_to_lock must be at least 2, got {self.frames_to_lock}")
        if self.max_relock_gap_frames < 1:
            raise ValueError(f"max_relock_gap_frames must be at least 1, got {self.max_relock_gap_frames}")

    def plausible(self, values: Sequence[float]) -> bool:
        """True when one frame's 7 values (N, N·mm, °C) could come from the sensor."""
        if not all(math.isfinite(v) for v in values):
            return False
        low, high = self.temperature_range_c
        return (
            all(abs(v) <= self.force_limit_n for v in values[0:3])
            and all(abs(v) <= self.torque_limit_nmm for v in values[3:6])
            and low <= values[6] <= high
        )

    def consistent(self, previous: Sequence[float], current: Sequence[float], frames_apart: int = 1) -> bool:
        """True when ``current`` can follow ``previous`` ``frames_apart`` frames later."""
        n = max(frames_apart, 1)
        return (
            all(abs(c - p) <= n * self.max_force_step_n for p, c in zip(previous[0:3], current[0:3], strict=True))
            and all(
                abs(c - p) <= n * self.max_torque_step_nmm for p, c in zip(previous[3:6], current[3:6], strict=True)
            )
            and abs(current[6] - previous[6]) <= n * self.max_temperature_step_c
        )


def encode_frame(force_n: Sequence[float], torque_nmm: Sequence[float], temperature_c: float) -> bytes:
    """The 28 bytes the sensor sends for one measurement (the inverse of the parser, for tests and replays).

    Parameters
    ----------
    force_n : sequence of 3 floats, N
    torque_nmm : sequence of 3 floats, N·mm
    temperature_c : float, °C
    """
    if len(force_n) != 3 or len(torque_nmm) != 3:
        raise ValueError(f"expected 3 force and 3 torque values, got {len(force_n)} and {len(torque_nmm)}")
    return _FRAME.pack(*force_n, *torque_nmm, temperature_c)


class Hex12Parser:
    """Incremental byte-stream parser: ``feed(bytes)`` returns the complete frames found, resyncing on its own.

    Parameters
    ----------
    rules : Hex12Plausibility
        Limits used to find and keep the frame boundary.
    """

    def __init__(self, rules: Hex12Plausibility | None = None) -> None:
        self._rules = rules or Hex12Plausibility()
        self._pending = bytearray()
        self._locked = False
        self._last_good: Frame | None = None
        self._skipped = 0  # bytes skipped since the lock was lost
        self._ever_locked = False
        self.lost_frames = 0
        """Frames lost to corruption (bytes skipped while re-locking, rounded up to whole frames)."""
        self.resyncs = 0
        """Times the lock was lost and found again."""

    @property
    def locked(self) -> bool:
        """True while the frame boundary is known."""
        return self._locked

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return every complete frame found, oldest first."""
        self._pending += data
        frames: list[Frame] = []
        while True:
            if not self._locked and not self._search():
                return frames
            if len(self._pending) < FRAME_BYTES:
                return frames
            values = _FRAME.unpack_from(self._pending)
            if self._last_good is None or (
                self._rules.plausible(values) and self._rules.consistent(self._last_good, values, self._gap_frames())
            ):
                frames.append(values)
                self._last_good = values
                self._skipped = 0
                del self._pending[:FRAME_BYTES]
            else:
                # Keep the bytes: the search restarts at this frame's first byte.
                self._locked = False

    def _gap_frames(self) -> int:
        """Frame periods between the last good frame and the one at the buffer's start."""
        return 1 + -(-self._skipped // FRAME_BYTES)

    def _search(self) -> bool:
        """Find the frame boundary and drop the bytes before it; False when more bytes are needed."""
        rules = self._rules
        window = rules.frames_to_lock * FRAME_BYTES
        if self._last_good is not None and self._gap_frames() > rules.max_relock_gap_frames:
            self._last_good = None  # too long ago to say anything about the stream now
        found = self._first_lock(window) if self._last_good is None else self._relock(window)
        if found is None:
            return False
        self._skip(found)
        if self._ever_locked:
            self.resyncs += 1
        self._ever_locked = True
        self._locked = True
        return True

    def _first_lock(self, window: int) -> int | None:
        """The offset whose window holds with the smoothest 7th value; skips bytes no offset can explain."""
        while len(self._pending) >= window + FRAME_BYTES - 1:
            scored = [
                (score, offset) for offset in range(FRAME_BYTES) if (score := self._window_score(offset)) is not None
            ]
            if scored:
                return min(scored)[1]
            self._skip(FRAME_BYTES)
        return None

    def _relock(self, window: int) -> int | None:
        """The first offset whose window holds and continues the last good frame; skips the offsets ruled out."""
        assert self._last_good is not None
        offset = 0
        while len(self._pending) - offset >= window:
            gap = 1 + -(-(self._skipped + offset) // FRAME_BYTES)
            if self._window_score(offset) is not None and self._rules.consistent(
                self._last_good, self._frame_at(offset), gap
            ):
                return offset
            offset += 1
        self._skip(offset)
        return None

    def _frame_at(self, offset: int) -> Frame:
        return _FRAME.unpack_from(self._pending, offset)

    def _window_score(self, offset: int) -> float | None:
        """Total variation of the 7th value over the lock window at ``offset``, or None when the window fails."""
        rules = self._rules
        previous: Frame | None = None
        variation = 0.0
        for k in range(rules.frames_to_lock):
            values = self._frame_at(offset + k * FRAME_BYTES)
            if not rules.plausible(values):
                return None
            if previous is not None:
                if not rules.consistent(previous, values):
                    return None
                variation += abs(values[6] - previous[6])
            previous = values
        return variation

    def _skip(self, n_bytes: int) -> None:
        if n_bytes == 0:
            return
        del self._pending[:n_bytes]
        if self._ever_locked:
            # Count the frame slots the skipped bytes belonged to, without counting a slot twice when one
            # re-lock is spread over several feed() calls.
            before = -(-self._skipped // FRAME_BYTES)
            self._skipped += n_bytes
            self.lost_frames += -(-self._skipped // FRAME_BYTES) - before


class Hex12Sensor(StreamingDevice[WrenchSample]):
    """The HEX 12 as a ``WrenchSensor``: a reader thread parses frames into ``WrenchSample`` (frame "sensor").

    Samples are stamped on the monotonic clock when their bytes arrive. When one read returns several frames, the
    earlier ones are stamped back from the arrival time at the nominal sample period (they did arrive earlier),
    never before the previous stamp.

    Parameters
    ----------
    port : str
        Serial device, e.g. ``/dev/ttyUSB0`` (Linux) or ``COM3``.
    baudrate : int
        2,000,000 for the HEX 12.
    sample_rate_hz : float
        The sensor's output rate, used only to space the stamps of frames read together.
    torque_to_nm : float
        Factor from the sensor's torque unit to N·m (1e-3: the HEX 12 reports N·mm).
    plausibility : Hex12Plausibility
        Resync rule limits.
    buffer_size : int
        Samples held between two ``drain()`` calls before the oldest are dropped.
    read_timeout_s : float
        Longest a read blocks, which bounds how long ``disconnect()`` waits for the reader thread.
    serial_factory : callable
        Opens the port (default ``serial.Serial``); takes the port name and keyword arguments ``baudrate``,
        ``timeout``.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        sample_rate_hz: float = 1000.0,
        torque_to_nm: float = 1e-3,
        plausibility: Hex12Plausibility | None = None,
        buffer_size: int = 10_000,
        read_timeout_s: float = 0.05,
        serial_factory: Callable[..., Any] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if sample_rate_hz <= 0:
            raise ValueError(f"sample_rate_hz must be positive, got {sample_rate_hz}")
        if read_timeout_s <= 0:
            raise ValueError(f"read_timeout_s must be positive, got {read_timeout_s}")
        super().__init__(f"HEX 12 on {port}", buffer_size=buffer_size, clock_ns=clock_ns)
        self._port_name = port
        self._baudrate = baudrate
        self._period_ns = round(1e9 / sample_rate_hz)
        self._torque_to_nm = torque_to_nm
        self._plausibility = plausibility or Hex12Plausibility()
        self._read_timeout_s = read_timeout_s
        self._serial_factory = serial_factory
        self._port: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._parser = Hex12Parser(self._plausibility)
        self._counted_lost = 0

    @property
    def resyncs(self) -> int:
        """Times the frame boundary was lost and found again since connect."""
        return self._parser.resyncs

    def _open(self) -> None:
        factory = self._serial_factory
        if factory is None:
            import serial  # vendor I/O only when the device is used

            factory = serial.Serial
        try:
            self._port = factory(self._port_name, baudrate=self._baudrate, timeout=self._read_timeout_s)
        except (OSError, ValueError) as exc:  # serial.SerialException derives from OSError
            raise DeviceError(
                f"cannot open the HEX 12 serial port {self._port_name!r} at {self._baudrate} baud: {exc}. "
                "Check that the sensor is plugged in, the port name in the device config, and that your user may "
                "open it (group dialout on Linux)."
            ) from exc
        self._parser = Hex12Parser(self._plausibility)
        self._counted_lost = 0
        self._stop.clear()
        self._thread = threading.Thread(target=self._read_loop, name=f"hex12-{self._port_name}", daemon=True)
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        try:
            if self._thread is not None:
                self._thread.join()
        finally:
            self._thread = None
            port, self._port = self._port, None
            if port is not None:
                port.close()

    def _read_loop(self) -> None:
        try:
            self._pump()
        except Exception as exc:  # an escaping error would end the thread silently: surface it instead
            self._fail(f"reader stopped ({type(exc).__name__}: {exc})", exc)

    def _pump(self) -> None:
        port = self._port
        while not self._stop.is_set():
            try:
                data = port.read(max(port.in_waiting, FRAME_BYTES))
            except OSError as exc:  # pyserial's SerialException is an OSError: the device vanished
                if not self._stop.is_set():
                    self._fail(f"serial port lost ({exc}); check the cable and reconnect", exc)
                return
            if data:
                self._handle_bytes(data, self._arrival.now_ns())

    def _handle_bytes(self, data: bytes, arrival_ns: int) -> None:
        frames = self._parser.feed(data)
        newly_lost = self._parser.lost_frames - self._counted_lost
        if newly_lost:
            self._buffer.count_dropped(newly_lost)
            self._counted_lost = self._parser.lost_frames
        n = len(frames)
        for i, values in enumerate(frames):
            t_ns = self._arrival.stamp(arrival_ns - (n - 1 - i) * self._period_ns)
            self._deliver(self._to_sample(t_ns, values))

    def _to_sample(self, t_ns: int, values: tuple[float, ...]) -> WrenchSample:
        force: NDArray[np.float64] = np.array(values[0:3], dtype=float)
        torque: NDArray[np.float64] = np.array(values[3:6], dtype=float) * self._torque_to_nm
        return WrenchSample(t_ns=t_ns, wrench=Wrench(force=force, torque=torque, frame="sensor"))
