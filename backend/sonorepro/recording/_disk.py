"""The recording's disk thread: the only code that touches the MCAP writer and the file after start-up.

Callers (a 500 Hz control loop, a capture thread) validate and encode a sample, append it to a pending list and
return at once: they never wait for compression, PNG encoding or an fsync. Every ``POLL_S`` the thread takes the
whole list (one wake-up per batch, not one per sample, so two threads do not fight over the GIL at 2 kHz), adds
the messages to the open chunk and, once the oldest not-yet-durable sample has waited ``interval_s``, closes the
chunk, writes it and fsyncs. A sync request (every event, and ``flush()``) wakes the thread at once and is
answered when everything handed over before it is on disk. A disk failure is stored and reported to every later
caller; it is never swallowed.
"""

from __future__ import annotations

import functools
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO

import numpy as np
from mcap.writer import Writer
from numpy.typing import NDArray

from sonorepro.recording import messages as msg

POLL_S = 0.01
"""How often (s) the disk thread collects handed-over samples."""
QUEUE_LIMIT = 100_000
"""Samples that may wait for the disk (about 50 s of a full replay); beyond it callers wait up to QUEUE_WAIT_S."""
QUEUE_WAIT_S = 5.0


@dataclass(slots=True)
class Pending:
    """One message on its way to disk. ``payload`` is the encoded message, or for ultrasound the raw frame (the
    disk thread PNG-encodes it). ``channel_metadata`` is used when the topic's channel is created."""

    spec: msg.StreamSpec
    t_ns: int
    payload: bytes | NDArray[np.uint8]
    handed_over: float
    channel_metadata: dict[str, str] | None = None


@dataclass(slots=True)
class _SyncRequest:
    done: threading.Event


class DiskWriter:
    """Owns ``mcap`` (already started, metadata written) and ``stream`` from now on; see the module docstring."""

    def __init__(self, stream: IO[bytes], mcap: Writer, interval_s: float, name: str) -> None:
        self._stream = stream
        self._mcap = mcap
        self._interval = interval_s
        self._pending: list[Pending | _SyncRequest] = []
        self._space = threading.Condition()  # guards _pending and _closing; notified when the thread took a batch
        self._wake = threading.Event()
        self._closing = False
        self._channels: dict[str, int] = {}
        self._written: dict[str, int] = {spec.topic: 0 for spec in msg.ALL_SPECS}
        self._durable = dict(self._written)
        self._syncs = 0
        self._oldest_unsynced: float | None = None
        self._last_sync = time.monotonic()
        self.failure: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"recording-disk:{name}", daemon=True)
        self._thread.start()

    @property
    def durable_counts(self) -> dict[str, int]:
        """Messages per topic that were fsynced at the last sync."""
        return dict(self._durable)  # replaced whole by the thread, never mutated in place

    @property
    def syncs(self) -> int:
        """Completed flush-and-fsync rounds."""
        return self._syncs

    def submit(self, item: Pending) -> bool:
        """Hand ``item`` to the disk thread; False when the backlog stayed full for ``QUEUE_WAIT_S``."""
        with self._space:
            if len(self._pending) >= QUEUE_LIMIT and not self._space.wait_for(
                lambda: len(self._pending) < QUEUE_LIMIT, timeout=QUEUE_WAIT_S
            ):
                return False
            self._pending.append(item)
        return True

    def sync(self) -> None:
        """Block until everything submitted before this call is fsynced (or the disk thread failed)."""
        done = threading.Event()
        with self._space:
            self._pending.append(_SyncRequest(done))
        self._wake.set()
        # A request that lost the race with finish() is never answered: stop waiting once the thread is gone.
        while not done.wait(0.05):
            if not self._thread.is_alive():
                return

    def finish(self) -> None:
        """Write what is pending, stop the thread, write the MCAP summary and fsync; a failure is left in
        ``failure``."""
        with self._space:
            self._closing = True
        self._wake.set()
        self._thread.join()
        try:
            if self.failure is None:
                self._mcap.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
        except OSError as exc:
            self.failure = exc
        finally:
            self._stream.close()

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        while True:
            self._wake.wait(POLL_S)
            self._wake.clear()
            with self._space:
                batch, self._pending = self._pending, []
                closing = self._closing
                self._space.notify_all()
            for item in batch:
                if isinstance(item, _SyncRequest):
                    self._guarded(self._sync)
                    item.done.set()
                else:
                    self._guarded(functools.partial(self._add, item))
            if self._sync_due():
                self._guarded(self._sync)
            if closing:
                return  # nothing can be submitted once closing is set, and this batch was the last

    def _sync_due(self) -> bool:
        """A sync is due once the oldest unsynced sample has waited ``interval``. When the thread is behind (a burst
        faster than the disk), syncing after every batch would only slow it further: then sync once an interval
        until the backlog is gone."""
        if self._oldest_unsynced is None:
            return False
        now = time.monotonic()
        if now < self._oldest_unsynced + self._interval:
            return False
        return not self._pending or now >= self._last_sync + self._interval

    def _guarded(self, action: Callable[[], None]) -> None:
        if self.failure is not None:
            return  # after a failure nothing more is written; callers are told by RecordingWriter
        try:
            action()
        except Exception as exc:  # stored and raised to every later caller, never swallowed
            self.failure = exc

    def _add(self, item: Pending) -> None:
        spec = item.spec
        channel = self._channels.get(spec.topic)
        if channel is None:
            schema = self._mcap.register_schema(spec.schema_name, spec.schema_encoding, spec.schema)
            channel = self._mcap.register_channel(
                spec.topic, spec.message_encoding, schema, item.channel_metadata or {}
            )
            self._channels[spec.topic] = channel
        payload = item.payload
        if isinstance(payload, np.ndarray):
            payload = msg.encode_image(item.t_ns, msg.encode_png(payload))
        self._mcap.add_message(
            channel, log_time=item.t_ns, data=payload, publish_time=item.t_ns, sequence=self._written[spec.topic]
        )
        self._written[spec.topic] += 1
        if self._oldest_unsynced is None:
            self._oldest_unsynced = item.handed_over

    def _sync(self) -> None:
        if self._oldest_unsynced is None:
            return
        self._mcap.flush()  # closes the open chunk and writes it to the OS
        os.fsync(self._stream.fileno())
        self._oldest_unsynced = None
        self._last_sync = time.monotonic()
        self._syncs += 1
        self._durable = dict(self._written)
