"""Straight-line moves sampled tick by tick, so the servo loop can stream them (servoL) instead of a blocking moveL.

A moveL cannot be interrupted from the loop: an operator abort would wait for it to finish (seen: 724 ms). A
``LinearMotion`` is a trapezoidal speed profile along the segment from ``start`` to ``end`` (orientation turned in
step with the position), which the loop samples each tick, checking the supervisor and the abort flag in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sonorepro import geometry
from sonorepro.hardware.interfaces import Pose

FloatArray = NDArray[np.float64]

_STILL_RAD = 1e-9
"""Rotations smaller than this (rad) are no rotation: the orientation is held, no quaternion maths per tick."""


def _trapezoid_duration(length: float, speed: float, accel: float) -> float:
    """Time (s) to cover ``length`` from rest to rest at most at ``speed`` with ``accel`` (any consistent units)."""
    if length <= 0.0:
        return 0.0
    if length >= speed * speed / accel:  # reaches cruise speed
        return length / speed + speed / accel
    return 2.0 * math.sqrt(length / accel)


@dataclass(frozen=True)
class LinearMotion:
    """A rest-to-rest straight move from ``start`` to ``end`` (m, wxyz, in ``base``).

    Progress along the segment follows a trapezoid with peak speed ``speed_m_s`` and acceleration ``accel_m_s2``;
    the orientation turns by the same fraction, and when the rotation (at ``angular_speed_rad_s``,
    ``angular_accel_rad_s2``) takes longer than the translation, the rotation's trapezoid sets the pace.
    Build with ``LinearMotion.between``.
    """

    start: Pose
    end: Pose
    duration_s: float
    _delta: FloatArray  # end - start position (3,) m
    _rotvec: FloatArray  # rotation (3,) rad in base taking the start orientation to the end one
    _accel_time_s: float  # length of the acceleration (and deceleration) phase in s
    _peak_rate: float  # peak progress rate (1/s)

    @classmethod
    def between(
        cls,
        start: Pose,
        end: Pose,
        speed_m_s: float,
        accel_m_s2: float,
        *,
        angular_speed_rad_s: float = 0.5,
        angular_accel_rad_s2: float = 2.0,
    ) -> LinearMotion:
        """The move from ``start`` to ``end``; raises ``ValueError`` on non-positive limits or non-finite poses."""
        limits = (speed_m_s, accel_m_s2, angular_speed_rad_s, angular_accel_rad_s2)
        if not all(math.isfinite(v) and v > 0.0 for v in limits):
            raise ValueError(f"speeds and accelerations must be positive and finite, got {limits}")
        p0, p1 = np.asarray(start.position, dtype=float), np.asarray(end.position, dtype=float)
        if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
            raise ValueError(f"move endpoints must be finite, got {p0.tolist()} -> {p1.tolist()}")
        delta = p1 - p0
        rotvec = np.asarray(geometry.orientation_error(end.orientation, start.orientation), dtype=float)
        length, angle = float(np.linalg.norm(delta)), float(np.linalg.norm(rotvec))
        # Normalise each axis to progress 0..1 and take the slower axis's trapezoid for both.
        candidates = [(length, speed_m_s, accel_m_s2), (angle, angular_speed_rad_s, angular_accel_rad_s2)]
        distance, speed, accel = max(candidates, key=lambda c: _trapezoid_duration(*c))
        duration = _trapezoid_duration(distance, speed, accel)
        if duration == 0.0:
            return cls(start, end, 0.0, delta, rotvec, 0.0, 0.0)
        accel_time = min(speed / accel, duration / 2.0)
        peak_rate = accel * accel_time / distance
        return cls(start, end, duration, delta, rotvec, accel_time, peak_rate)

    def progress(self, t_s: float) -> tuple[float, float]:
        """Progress 0..1 along the move and its rate (1/s) at ``t_s`` seconds after the start."""
        if self.duration_s == 0.0 or t_s >= self.duration_s:
            return 1.0, 0.0
        if t_s <= 0.0:
            return 0.0, 0.0
        ta, peak, total = self._accel_time_s, self._peak_rate, self.duration_s
        if t_s < ta:
            return 0.5 * peak / ta * t_s * t_s, peak / ta * t_s
        if t_s <= total - ta:
            return 0.5 * peak * ta + peak * (t_s - ta), peak
        left = total - t_s
        return 1.0 - 0.5 * peak / ta * left * left, peak / ta * left

    def sample(self, t_s: float) -> tuple[Pose, FloatArray]:
        """The pose to command ``t_s`` seconds after the start and its translational velocity (3,) m/s."""
        s, rate = self.progress(t_s)
        position = np.asarray(self.start.position, dtype=float) + s * self._delta
        if float(np.linalg.norm(self._rotvec)) < _STILL_RAD:
            orientation = np.asarray(self.start.orientation, dtype=float)
        elif s >= 1.0:
            orientation = np.asarray(self.end.orientation, dtype=float)
        else:
            orientation = geometry.normalize(
                geometry.multiply(geometry.from_rotvec(s * self._rotvec), self.start.orientation)
            )
        return Pose(position, orientation), rate * self._delta
