"""``LinearMotion``: the streamed straight move. Oracles: the endpoints, finite differences of the sampled poses
(speed and acceleration limits, the reported velocity), the closed-form trapezoid durations, and straightness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sonorepro import geometry
from sonorepro.control.motion import LinearMotion
from sonorepro.hardware.interfaces import Pose

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # probe pointing down (base -z)
DT = 0.002


def _samples(motion: LinearMotion) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and velocities (n, 3) every tick, a few ticks past the end."""
    t = np.arange(0.0, motion.duration_s + 5 * DT, DT)
    poses, velocities = zip(*(motion.sample(ti) for ti in t), strict=True)
    return np.array([p.position for p in poses]), np.array(velocities)


@pytest.mark.parametrize(
    ("length_m", "expected_s"),
    [(0.05, 0.05 / 0.05 + 0.05 / 0.5), (0.002, 2.0 * math.sqrt(0.002 / 0.5))],  # cruise; never reaches speed
)
def test_translation_follows_the_trapezoid_within_its_limits(length_m: float, expected_s: float) -> None:
    start = Pose(np.array([0.3, -0.1, 0.1]), DOWN)
    end = Pose(start.position + np.array([0.0, 0.6, -0.8]) * length_m, DOWN)
    motion = LinearMotion.between(start, end, 0.05, 0.5)
    assert motion.duration_s == pytest.approx(expected_s)
    positions, velocities = _samples(motion)
    assert positions[0] == pytest.approx(start.position)
    assert positions[-1] == pytest.approx(end.position)
    # Straight: every sample on the segment; monotonic progress along it.
    along = (positions - start.position) @ np.array([0.0, 0.6, -0.8])
    off_line = positions - start.position - np.outer(along, [0.0, 0.6, -0.8])
    assert np.abs(off_line).max() < 1e-12
    assert np.all(np.diff(along) >= -1e-15)
    # Finite differences stay within the limits and match the reported velocity.
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=1) / DT
    assert speed.max() <= 0.05 + 1e-9
    assert np.abs(np.diff(speed)).max() / DT <= 0.5 * 1.05  # finite-difference error at the phase corners
    mid = 0.5 * (velocities[1:] + velocities[:-1])
    assert np.diff(positions, axis=0) / DT == pytest.approx(mid, abs=0.5 * 0.5 * DT)  # exact but at corners


def test_a_pure_rotation_is_paced_by_the_angular_limits() -> None:
    start = Pose(np.array([0.3, -0.1, 0.1]), DOWN)
    turned = geometry.normalize(geometry.multiply(geometry.from_rotvec([0.0, 0.0, 0.4]), DOWN))
    motion = LinearMotion.between(start, Pose(start.position, turned), 0.05, 0.5, angular_speed_rad_s=0.5)
    assert motion.duration_s == pytest.approx(0.4 / 0.5 + 0.5 / 2.0)
    angles = [
        float(np.linalg.norm(geometry.orientation_error(motion.sample(t)[0].orientation, DOWN)))
        for t in np.arange(0.0, motion.duration_s + DT, DT)
    ]
    assert angles[-1] == pytest.approx(0.4)
    assert np.diff(angles).max() / DT <= 0.5 + 1e-6


def test_no_move_is_done_at_once() -> None:
    pose = Pose(np.array([0.3, -0.1, 0.1]), DOWN)
    motion = LinearMotion.between(pose, pose, 0.05, 0.5)
    assert motion.duration_s == 0.0
    sampled, velocity = motion.sample(0.0)
    assert sampled.position == pytest.approx(pose.position)
    assert velocity == pytest.approx(np.zeros(3))


@pytest.mark.parametrize(
    ("speed", "accel", "end"),
    [(0.0, 0.5, [0.3, 0.0, 0.1]), (0.05, -1.0, [0.3, 0.0, 0.1]), (0.05, 0.5, [math.nan, 0.0, 0.1])],
)
def test_bad_moves_are_refused(speed: float, accel: float, end: list[float]) -> None:
    with pytest.raises(ValueError, match="finite"):
        LinearMotion.between(Pose(np.array([0.3, -0.1, 0.1]), DOWN), Pose(np.array(end), DOWN), speed, accel)
