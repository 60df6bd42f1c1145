"""Faults on demand: what the simulator breaks, and when, so tests can prove the system copes.

Times are seconds since the world was created (simulated seconds; in real-time mode, wall seconds since then).
A plan is data only; ``SimWorld`` applies it while it steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

DeviceName = Literal["robot", "wrench_sensor", "tracker", "ultrasound"]
DEVICE_NAMES: tuple[str, ...] = ("robot", "wrench_sensor", "tracker", "ultrasound")


def _check_time(name: str, t_s: float) -> None:
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"{name} must be a finite time in seconds >= 0 since the world started, got {t_s!r}")


@dataclass(frozen=True, slots=True)
class Disconnect:
    """``device`` loses its connection at ``at_s``: it reports ``connected == False`` and its reads raise
    ``DeviceNotConnectedError`` until somebody calls ``connect()`` again."""

    device: DeviceName
    at_s: float

    def __post_init__(self) -> None:
        if self.device not in DEVICE_NAMES:
            raise ValueError(f"unknown device {self.device!r}; expected one of {', '.join(DEVICE_NAMES)}")
        _check_time("Disconnect.at_s", self.at_s)


@dataclass(frozen=True, slots=True)
class Window:
    """A time span ``[start_s, end_s)`` in seconds since the world started."""

    start_s: float
    end_s: float

    def __post_init__(self) -> None:
        _check_time("Window.start_s", self.start_s)
        _check_time("Window.end_s", self.end_s)
        if self.end_s <= self.start_s:
            raise ValueError(f"window must end after it starts, got [{self.start_s}, {self.end_s})")

    def contains(self, t_s: float) -> bool:
        """True when ``t_s`` lies in the window."""
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True, slots=True)
class FaultPlan:
    """Every fault the world will inject.

    Attributes
    ----------
    disconnects : tuple of Disconnect
        Devices that drop their connection at a given time.
    protective_stops_at_s : tuple of float
        Times at which the robot's controller raises a protective stop on its own (as a real UR does for
        reasons outside our software: a joint limit, a collision elsewhere).
    tracker_dropouts : tuple of Window
        Bursts in which the tracker loses the rigid body (samples with ``valid=False``).
    dropped_image_windows : tuple of Window
        Spans in which the ultrasound source delivers no frames (counted in its ``dropped``).
    image_drop_probability : float
        Chance in [0, 1) that any single ultrasound frame is lost.
    """

    disconnects: tuple[Disconnect, ...] = ()
    protective_stops_at_s: tuple[float, ...] = ()
    tracker_dropouts: tuple[Window, ...] = ()
    dropped_image_windows: tuple[Window, ...] = ()
    image_drop_probability: float = 0.0

    def __post_init__(self) -> None:
        for t_s in self.protective_stops_at_s:
            _check_time("protective stop time", t_s)
        if not 0.0 <= self.image_drop_probability < 1.0:
            raise ValueError(f"image_drop_probability must be in [0, 1), got {self.image_drop_probability!r}")

    def tracker_lost(self, t_s: float) -> bool:
        """True when a planned dropout burst covers ``t_s``."""
        return any(w.contains(t_s) for w in self.tracker_dropouts)

    def image_window_dropped(self, t_s: float) -> bool:
        """True when a planned frame-drop window covers ``t_s``."""
        return any(w.contains(t_s) for w in self.dropped_image_windows)
