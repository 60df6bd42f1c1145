"""Hand-over of samples from a device's reader thread to the caller, shared by the streaming drivers.

A vendor library or a reader thread delivers samples on its own thread; the control or recording loop takes them
with ``drain()``/``latest()``. The producer must never wait on the consumer (a blocked Clarius callback or serial
reader loses data upstream), so the hand-over is a lock held for O(1) work and a bounded deque that drops the
oldest sample when full, counting what it dropped.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from typing import Generic, Self, TypeVar

from sonorepro.hardware.interfaces import DeviceError, DeviceNotConnectedError

SampleT = TypeVar("SampleT")


class SampleBuffer(Generic[SampleT]):
    """Thread-safe bounded FIFO with a latest slot and a dropped counter.

    Parameters
    ----------
    capacity : int
        Most samples held between two ``drain()`` calls; older ones are dropped (and counted) beyond it.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"buffer capacity must be at least 1 sample, got {capacity}")
        self._lock = threading.Lock()
        self._queue: deque[SampleT] = deque()
        self._capacity = capacity
        self._latest: SampleT | None = None
        self._dropped = 0

    def push(self, sample: SampleT) -> None:
        """Append ``sample`` (producer side, never blocks beyond the O(1) critical section)."""
        with self._lock:
            if len(self._queue) >= self._capacity:
                self._queue.popleft()
                self._dropped += 1
            self._queue.append(sample)
            self._latest = sample

    def count_dropped(self, n: int) -> None:
        """Count ``n`` samples lost before they reached the buffer (corrupt frames)."""
        with self._lock:
            self._dropped += n

    def drain(self) -> list[SampleT]:
        """Every sample pushed since the last call, oldest first."""
        with self._lock:
            samples = list(self._queue)
            self._queue.clear()
        return samples

    def latest(self) -> SampleT | None:
        """The newest sample pushed (kept after ``drain``), or None before the first one."""
        with self._lock:
            return self._latest

    @property
    def pending(self) -> int:
        """Samples waiting for the next ``drain()``."""
        with self._lock:
            return len(self._queue)

    @property
    def dropped(self) -> int:
        """Samples lost to overflow or counted by ``count_dropped`` since the last ``reset()``."""
        with self._lock:
            return self._dropped

    def reset(self) -> None:
        """Forget every sample and zero the dropped counter (on connect)."""
        with self._lock:
            self._queue.clear()
            self._latest = None
            self._dropped = 0


class ArrivalClock:
    """Strictly increasing monotonic nanosecond stamps for samples timed by their arrival.

    Two samples read in the same instant must still be ordered, and a recording must never see time run
    backwards, so each stamp is at least one nanosecond after the previous one.

    Parameters
    ----------
    clock_ns : callable
        The monotonic clock, ``time.monotonic_ns`` on a live system.
    """

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._clock_ns = clock_ns
        self._last_ns: int | None = None
        self._lock = threading.Lock()

    def now_ns(self) -> int:
        """The underlying clock's current time (ns), not advancing the stamp sequence."""
        return self._clock_ns()

    def stamp(self, at_ns: int | None = None) -> int:
        """A stamp for a sample that arrived at ``at_ns`` (default: now), after every stamp handed out before."""
        t_ns = self._clock_ns() if at_ns is None else at_ns
        with self._lock:
            if self._last_ns is not None and t_ns <= self._last_ns:
                t_ns = self._last_ns + 1
            self._last_ns = t_ns
        return t_ns


class DeviceClockMapper:
    """Maps a device's own sample clock onto the monotonic clock, so a sample is stamped when it was measured.

    The offset is the smallest (monotonic arrival - device time) seen so far: the sample with the least transport
    latency bounds it best. A device clock that runs backwards (the device restarted) resets the offset. Stamps
    are strictly increasing (``ArrivalClock``).

    Parameters
    ----------
    clock_ns : callable
        The monotonic clock, ``time.monotonic_ns`` on a live system.
    """

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._clock_ns = clock_ns
        self._stamps = ArrivalClock(clock_ns)
        self._offset_ns: int | None = None
        self._last_device_ns: int | None = None

    def reset(self) -> None:
        """Forget the offset (after a reconnect: the transport latency may have changed)."""
        self._offset_ns = None
        self._last_device_ns = None

    def stamp(self, device_time_ns: int) -> int:
        """The monotonic time stamp (ns) of a sample the device timed at ``device_time_ns``, read just now."""
        if self._last_device_ns is not None and device_time_ns < self._last_device_ns:
            self._offset_ns = None
        self._last_device_ns = device_time_ns
        candidate = self._clock_ns() - device_time_ns
        if self._offset_ns is None or candidate < self._offset_ns:
            self._offset_ns = candidate
        return self._stamps.stamp(device_time_ns + self._offset_ns)


class StreamingDevice(ABC, Generic[SampleT]):
    """Lifecycle, hand-over and failure reporting shared by drivers whose samples arrive on another thread.

    Subclasses implement ``_open()`` (start the stream; raise ``DeviceError`` saying what to check) and
    ``_close()`` (stop it and release the resource), and deliver samples with ``_deliver``. A producer thread that
    fails calls ``_fail``: the device then reports ``connected`` False, ``drain()`` hands out the samples that
    arrived before the failure and then raises the error, and ``latest()`` raises it, so a failure is surfaced to
    the caller instead of looking like a quiet sensor.

    Parameters
    ----------
    name : str
        What the device is, for error messages ("HEX 12 on /dev/ttyUSB0").
    buffer_size : int
        Samples held between two ``drain()`` calls before the oldest are dropped.
    clock_ns : callable
        The monotonic clock used for arrival stamps.
    """

    def __init__(self, name: str, *, buffer_size: int, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._name = name
        self._buffer: SampleBuffer[SampleT] = SampleBuffer(buffer_size)
        self._arrival = ArrivalClock(clock_ns)
        self._is_open = False
        self._failure: DeviceError | None = None
        self._failure_lock = threading.Lock()

    # Lifecycle -------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the stream; a no-op when already connected. Raises ``DeviceError`` saying what to check."""
        if self._is_open and self._current_failure() is None:
            return
        if self._is_open:
            self.disconnect()
        self._buffer.reset()
        with self._failure_lock:
            self._failure = None
        self._open()
        self._is_open = True

    def disconnect(self) -> None:
        """Stop the stream and release the device; safe to call twice."""
        if not self._is_open:
            return
        try:
            self._close()
        finally:
            self._is_open = False

    @property
    def connected(self) -> bool:
        """True while the stream is open and its producer has not failed."""
        return self._is_open and self._current_failure() is None

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.disconnect()

    # Consumer side ---------------------------------------------------------------------------------------------
    def drain(self) -> list[SampleT]:
        """Every sample received since the last call, oldest first.

        Raises ``DeviceNotConnectedError`` before ``connect()``/after ``disconnect()``, and the producer's
        ``DeviceError`` once the samples that arrived before a failure have been handed out.
        """
        self._require_open()
        samples = self._buffer.drain()
        failure = self._current_failure()
        if failure is not None and not samples:
            raise failure
        return samples

    def latest(self) -> SampleT | None:
        """The newest sample, or None before the first one; raises the producer's ``DeviceError`` after a failure."""
        self._require_open()
        failure = self._current_failure()
        if failure is not None:
            raise failure
        return self._buffer.latest()

    @property
    def dropped(self) -> int:
        """Samples lost to buffer overflow or corrupt data since connect."""
        return self._buffer.dropped

    # Producer side ---------------------------------------------------------------------------------------------
    def _deliver(self, sample: SampleT) -> None:
        self._buffer.push(sample)

    def _fail(self, message: str, cause: BaseException | None = None) -> None:
        error = DeviceError(f"{self._name}: {message}")
        error.__cause__ = cause
        with self._failure_lock:
            if self._failure is None:
                self._failure = error

    # Hooks ------------------------------------------------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None:
        """Open the vendor connection and start producing samples (``connect`` calls it once)."""

    @abstractmethod
    def _close(self) -> None:
        """Stop producing and release the vendor connection (``disconnect`` calls it once)."""

    def _current_failure(self) -> DeviceError | None:
        with self._failure_lock:
            return self._failure

    def _require_open(self) -> None:
        if not self._is_open:
            raise DeviceNotConnectedError(f"{self._name} is not connected; call connect() first")
