"""Capture: drain live devices into a ``RecordingWriter`` on a thread of its own.

``CaptureSession`` polls the devices given (any implementation of the Protocols in
``sonorepro.hardware.interfaces``: real drivers, the simulator, test fakes) at ``poll_hz``, writes every new sample,
and counts them per stream. A device or writer failure stops the capture and is raised by ``stop()`` / ``check()``
as a ``CaptureError`` naming the stream, never swallowed. A stream that had been delivering and then sends nothing
for ``stale_after_s`` (wall clock) is a failure too: a sensor that silently stops must end the recording loudly.

This module is not imported by ``sonorepro.recording``: the recording format stays free of device code.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING

from sonorepro.recording.writer import RecordingWriter

if TYPE_CHECKING:
    from sonorepro.hardware.interfaces import PoseTracker, Robot, UltrasoundSource, WrenchSensor

STREAMS = ("wrench", "pose", "images", "robot")


class CaptureError(RuntimeError):
    """Capture stopped: a device failed, a stream went silent, or the writer refused a sample. The message names
    the stream; ``__cause__`` is the original error."""


@dataclass(frozen=True)
class CaptureStats:
    """Samples written per stream, samples the devices reported lost (``dropped``), polls made, and the wall
    time the session ran (s)."""

    counts: dict[str, int]
    dropped: dict[str, int]
    polls: int
    elapsed_s: float


class CaptureSession:
    """Drains devices into ``writer`` until stopped.

    Parameters
    ----------
    writer : RecordingWriter
        Receives every sample; the session never closes it (its owner does).
    wrench_sensor, tracker, ultrasound, robot : device, optional
        Connected devices; at least one. The robot is sampled with ``read_state()`` once per poll, so its stream
        has at most ``poll_hz`` states per second (the control loop records 500 Hz robot states itself).
    poll_hz : float
        Polls per second (Hz) of the capture thread.
    stale_after_s : float or None
        Fail when a stream sends nothing new for this long (s, wall clock) while the thread runs; None disables.
    before_poll : callable, optional
        Called at the start of every poll, e.g. ``world.sync`` for a real-time simulated world.
    """

    def __init__(
        self,
        writer: RecordingWriter,
        *,
        wrench_sensor: WrenchSensor | None = None,
        tracker: PoseTracker | None = None,
        ultrasound: UltrasoundSource | None = None,
        robot: Robot | None = None,
        poll_hz: float = 500.0,
        stale_after_s: float | None = 2.0,
        before_poll: Callable[[], None] | None = None,
    ) -> None:
        if not poll_hz > 0:
            raise ValueError(f"poll_hz must be positive, got {poll_hz}")
        if stale_after_s is not None and not stale_after_s > 0:
            raise ValueError(f"stale_after_s must be positive or None, got {stale_after_s}")
        devices = {"wrench": wrench_sensor, "pose": tracker, "images": ultrasound, "robot": robot}
        self._streams = [name for name, device in devices.items() if device is not None]
        if not self._streams:
            raise ValueError("CaptureSession needs at least one device (wrench_sensor, tracker, ultrasound, robot)")
        self._writer = writer
        self._wrench_sensor = wrench_sensor
        self._tracker = tracker
        self._ultrasound = ultrasound
        self._robot = robot
        self._period_s = 1.0 / poll_hz
        self._stale_after_s = stale_after_s
        self._before_poll = before_poll
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(self._streams, 0)
        self._polls = 0
        self._last_robot_ns: int | None = None
        self._last_new: dict[str, float] = {}
        self._error: CaptureError | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started_at: float | None = None
        self._stopped_at: float | None = None

    # ------------------------------------------------------------------ public API

    @property
    def streams(self) -> list[str]:
        """The streams this session captures, among "wrench", "pose", "images", "robot"."""
        return list(self._streams)

    @property
    def counts(self) -> dict[str, int]:
        """Samples written so far per stream."""
        with self._lock:
            return dict(self._counts)

    @property
    def error(self) -> CaptureError | None:
        """The failure that stopped the capture thread, or None."""
        return self._error

    @property
    def running(self) -> bool:
        """True while the capture thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def poll_once(self) -> int:
        """Drain every device once and write what arrived; returns the number of samples written.

        Use it directly to capture in simulated time (advance the world, then poll), or let ``start()`` call it.

        Raises
        ------
        CaptureError
            When a device or the writer fails; the stream is named and the cause chained.
        """
        if self._before_poll is not None:
            self._guard("before_poll", self._before_poll)
        written = 0
        if self._wrench_sensor is not None:
            written += self._guard("wrench", self._drain_wrench)
        if self._tracker is not None:
            written += self._guard("pose", self._drain_pose)
        if self._ultrasound is not None:
            written += self._guard("images", self._drain_images)
        if self._robot is not None:
            written += self._guard("robot", self._read_robot)
        with self._lock:
            self._polls += 1
        return written

    def start(self) -> None:
        """Start the capture thread. Raises ``RuntimeError`` when it was started before."""
        if self._thread is not None:
            raise RuntimeError("this CaptureSession was already started; create a new one")
        now = time.monotonic()
        self._started_at = now
        self._last_new = dict.fromkeys(self._streams, now)
        self._thread = threading.Thread(target=self._run, name=f"capture:{self._writer.path.name}", daemon=True)
        self._thread.start()

    def check(self) -> None:
        """Raise the capture thread's ``CaptureError`` if it failed (call it from the owner's loop)."""
        if self._error is not None:
            raise self._error

    def stop(self) -> CaptureStats:
        """Stop the thread, drain what the devices still hold, and return the statistics.

        Raises
        ------
        CaptureError
            When the capture had failed (the samples before the failure are in the writer).
        """
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._stopped_at = time.monotonic()
        if self._error is None:
            try:
                self.poll_once()
            except CaptureError as exc:
                self._error = exc
        self.check()
        return self.stats()

    def stats(self) -> CaptureStats:
        """Counts, device-reported losses, polls and elapsed wall time so far."""
        dropped: dict[str, int] = {}
        if self._wrench_sensor is not None:
            dropped["wrench"] = int(self._wrench_sensor.dropped)
        for name, device in (("pose", self._tracker), ("images", self._ultrasound)):
            lost = getattr(device, "dropped", None)
            if isinstance(lost, int):
                dropped[name] = lost
        end = self._stopped_at if self._stopped_at is not None else time.monotonic()
        elapsed = 0.0 if self._started_at is None else end - self._started_at
        with self._lock:
            return CaptureStats(dict(self._counts), dropped, self._polls, elapsed)

    def __enter__(self) -> CaptureSession:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            self.stop()
        except CaptureError:
            if exc is None:
                raise
            # The body's own exception is the one to see; the capture failure stays on ``self.error``.

    # ------------------------------------------------------------------ internals

    def _run(self) -> None:
        next_tick = time.monotonic()
        while not self._stop.is_set():
            try:
                self.poll_once()
                self._check_stale()
            except CaptureError as exc:
                self._error = exc
                return
            next_tick += self._period_s
            delay = next_tick - time.monotonic()
            if delay < 0:  # fell behind (a slow device call): restart the schedule instead of bursting
                next_tick = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    def _guard(self, stream: str, action: Callable[[], int | None]) -> int:
        try:
            return int(action() or 0)
        except Exception as exc:  # every failure becomes a CaptureError naming its stream; nothing is swallowed
            raise CaptureError(f"capturing {stream} failed: {type(exc).__name__}: {exc}") from exc

    def _check_stale(self) -> None:
        if self._stale_after_s is None:
            return
        now = time.monotonic()
        for stream, seen in self._last_new.items():
            if now - seen > self._stale_after_s:
                raise CaptureError(
                    f"{stream} sent nothing for {now - seen:.1f} s (limit {self._stale_after_s} s): "
                    "is the device unplugged, powered off or paused?"
                )

    def _wrote(self, stream: str, n: int) -> int:
        if n:
            with self._lock:
                self._counts[stream] += n
            if stream in self._last_new:
                self._last_new[stream] = time.monotonic()
        return n

    def _drain_wrench(self) -> int:
        assert self._wrench_sensor is not None
        samples = self._wrench_sensor.drain()
        for s in samples:
            self._writer.write_wrench(s.t_ns, s.wrench.force, s.wrench.torque, s.wrench.frame)
        return self._wrote("wrench", len(samples))

    def _drain_pose(self) -> int:
        assert self._tracker is not None
        samples = self._tracker.drain()
        for s in samples:
            self._writer.write_pose(s.t_ns, s.pose.position, s.pose.orientation, s.valid)
        return self._wrote("pose", len(samples))

    def _drain_images(self) -> int:
        assert self._ultrasound is not None
        frames = self._ultrasound.drain()
        for f in frames:
            self._writer.write_image(f.t_ns, f.image, f.mm_per_pixel)
        return self._wrote("images", len(frames))

    def _read_robot(self) -> int:
        assert self._robot is not None
        state = self._robot.read_state()
        if self._last_robot_ns is not None and state.t_ns <= self._last_robot_ns:
            return 0  # no new state since the last poll
        self._last_robot_ns = state.t_ns
        self._writer.write_robot(
            state.t_ns,
            state.tcp_pose.position,
            state.tcp_pose.orientation,
            state.tcp_wrench.force,
            state.tcp_wrench.torque,
            state.joint_positions,
            state.mode.value,
        )
        return self._wrote("robot", 1)
