"""Which scan or live recording holds each robot of this server: one at a time, whichever it is."""

from __future__ import annotations

import threading

from sonorepro.services.errors import ConflictError


class RobotReservations:
    """An in-process lock table ``robot -> holder`` (e.g. ``"scan <id>"``, ``"recording <id>"``).

    The server process owns the robots, so this table is the truth while it runs; the scans and recordings
    tables say what a previous process left active (checked by the managers when they claim).
    """

    def __init__(self) -> None:
        self._holders: dict[str, str] = {}
        self._lock = threading.Lock()

    def claim(self, robot: str, holder: str) -> None:
        """Reserve ``robot`` for ``holder``.

        Raises
        ------
        ConflictError
            Another holder has it (field ``robot``, HTTP 409).
        """
        with self._lock:
            current = self._holders.get(robot)
            if current is not None:
                raise ConflictError(f"robot {robot!r} is busy with {current}", field="robot")
            self._holders[robot] = holder

    def release(self, robot: str, holder: str) -> None:
        """Free ``robot`` if ``holder`` still has it (a no-op otherwise)."""
        with self._lock:
            if self._holders.get(robot) == holder:
                del self._holders[robot]

    def holder(self, robot: str) -> str | None:
        with self._lock:
            return self._holders.get(robot)
