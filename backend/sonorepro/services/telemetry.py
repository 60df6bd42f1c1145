"""Live telemetry of a running scan, from the control thread to any number of WebSocket clients.

The control loop calls :meth:`TelemetryHub.publish` from its own thread; that call never blocks and never waits
for a client: each subscriber has a small ring buffer that drops its oldest message when full, and state messages
are thinned to ``state_hz`` and ultrasound frames to ``image_hz`` before anything is encoded.

Message types (JSON objects, the ``type`` field tells which):
- ``{"type": "state", "t_s", "phase", "contact_force_n", "target_force_n", "target_std_n", "progress",
  "position_m": [3], "orientation_wxyz": [4]}``; a live recording's: ``{"type": "state", "t_s", "force_n",
  "contact_force_n", "contact", "tracking_valid", "elapsed_s"}``
- ``{"type": "image", "t_s", "jpeg_base64", "mm_per_pixel": [2]}``
- ``{"type": "status", "status", "detail"}``: the scan's status changed (the last message has a final status).
"""

from __future__ import annotations

import asyncio
import base64
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from sonorepro.services.jsonable import plain_json

_STATE_FIELDS = {
    "phase": ("phase",),
    "contact_force_n": ("contact_force", "contact_force_n", "force_n"),
    "target_force_n": ("target_force", "target_force_n"),
    "target_std_n": ("target_std", "target_std_n"),
    "progress": ("progress",),
    "position_m": ("position", "tcp_position", "position_m"),
    "orientation_wxyz": ("orientation", "tcp_orientation", "orientation_wxyz"),
    # A live recording's state (sonorepro.services.recordings) carries these instead of the targets.
    "force_n": ("force_n",),
    "contact": ("contact",),
    "tracking_valid": ("tracking_valid",),
    "elapsed_s": ("elapsed_s",),
}


def state_message(sample: Any) -> dict[str, Any]:
    """A ``state`` message from a control telemetry sample (any object or mapping with the contract's fields)."""
    get = sample.get if isinstance(sample, dict) else lambda name, default=None: getattr(sample, name, default)
    message: dict[str, Any] = {"type": "state"}
    t_ns = get("t_ns", None)
    message["t_s"] = float(t_ns) / 1e9 if t_ns is not None else plain_json(get("t_s", None))
    for key, names in _STATE_FIELDS.items():
        for name in names:
            value = get(name, None)
            if value is not None:
                message[key] = plain_json(value)
                break
    return message


def image_message(t_s: float, image: np.ndarray, mm_per_pixel: tuple[float, float]) -> dict[str, Any]:
    """An ``image`` message: the frame as JPEG (OpenCV, about 8 ms for 640x480), base64 in JSON."""
    import cv2

    ok, encoded = cv2.imencode(".jpg", np.ascontiguousarray(image, dtype=np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        raise ValueError("the ultrasound frame could not be JPEG-encoded")
    return {
        "type": "image",
        "t_s": float(t_s),
        "jpeg_base64": base64.b64encode(encoded.tobytes()).decode(),
        "mm_per_pixel": [float(mm_per_pixel[0]), float(mm_per_pixel[1])],
    }


def status_message(status: str, detail: str = "") -> dict[str, Any]:
    return {"type": "status", "status": status, "detail": detail}


class Subscriber:
    """One client's view of a hub: a bounded buffer read from its event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxlen: int = 64) -> None:
        self._loop = loop
        self._buffer: deque[dict[str, Any]] = deque(maxlen=maxlen)
        self._ready = asyncio.Event()
        self.closed = False

    def push(self, message: dict[str, Any]) -> None:
        self._buffer.append(message)
        try:
            self._loop.call_soon_threadsafe(self._ready.set)
        except RuntimeError:  # the client's loop is gone: it will be unsubscribed
            self.closed = True

    async def next(self) -> dict[str, Any]:
        """The next message, waiting for one if needed."""
        while not self._buffer:
            await self._ready.wait()
            self._ready.clear()
        return self._buffer.popleft()


class TelemetryHub:
    """Fan-out of one scan's telemetry."""

    def __init__(self, *, state_hz: float = 50.0, image_hz: float = 5.0) -> None:
        self._state_period = 1.0 / state_hz
        self._image_period = 1.0 / image_hz
        self._last_state = -np.inf
        self._last_image = -np.inf
        self._subscribers: set[Subscriber] = set()
        self._lock = threading.Lock()
        self.last_status: dict[str, Any] | None = None
        #: Called with the scan progress 0..1 at most once a second (the scan manager stores it).
        self.progress_listener: Callable[[float], None] | None = None
        self._last_progress = -np.inf

    def subscribe(self, loop: asyncio.AbstractEventLoop) -> Subscriber:
        subscriber = Subscriber(loop)
        with self._lock:
            self._subscribers.add(subscriber)
            if self.last_status is not None:
                subscriber.push(self.last_status)
        return subscriber

    def unsubscribe(self, subscriber: Subscriber) -> None:
        with self._lock:
            self._subscribers.discard(subscriber)

    def _broadcast(self, message: dict[str, Any]) -> None:
        with self._lock:
            subscribers = list(self._subscribers)
        for subscriber in subscribers:
            subscriber.push(message)

    def publish_state(self, sample: Any) -> None:
        """From the control loop's telemetry thread (never the tick); thinned to ``state_hz``."""
        now = time.monotonic()
        progress = getattr(sample, "progress", None)
        if self.progress_listener is not None and progress is not None and now - self._last_progress >= 1.0:
            self._last_progress = now
            self.progress_listener(float(progress))
        if now - self._last_state < self._state_period or not self._subscribers:
            return
        self._last_state = now
        self._broadcast(state_message(sample))

    def publish_image(self, t_s: float, image: np.ndarray, mm_per_pixel: tuple[float, float]) -> None:
        """A frame, thinned to ``image_hz`` before it is encoded."""
        now = time.monotonic()
        if now - self._last_image < self._image_period or not self._subscribers:
            return
        self._last_image = now
        self._broadcast(image_message(t_s, image, mm_per_pixel))

    def publish_status(self, status: str, detail: str = "") -> None:
        message = status_message(status, detail)
        self.last_status = message
        self._broadcast(message)
