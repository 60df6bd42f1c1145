"""Synthetic CoLeCT-format demonstrations with human variance, shared by the learning tests and benchmarks.

A simulated sonographer slides the probe along a straight line on a flat patient, pressing at a contact level that
differs between takes, and (in the compression scenario) presses and releases at fixed sites along the vein, standing
still there or, like a real hand, still sliding slowly (``press_speed_ratio``).
Speed, travel, contact level, compression peak and timing all vary between takes, at least as much as the paper's
recordings did (DESIGN.md, "The simulator"). Rows come at about 1 kHz; a pose arrives on about one row in ten.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

HEADER = "timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,torque_z"


@dataclass(frozen=True)
class TakeTruth:
    """What the synthetic sonographer did, for tests to compare against."""

    contact_start_s: float
    contact_end_s: float
    travel_m: float
    contact_force_n: float
    compression_sites_m: tuple[float, ...]
    compression_peaks_n: tuple[float, ...]


def _smooth_step(x: np.ndarray) -> np.ndarray:
    c = np.clip(x, 0.0, 1.0)
    return c * c * (3.0 - 2.0 * c)


def synthesize_take(
    rng: np.random.Generator,
    *,
    compressions: int = 3,
    rate_hz: float = 1000.0,
    duration_s: float = 20.0,
    press_speed_ratio: float = 0.0,
) -> tuple[np.ndarray, TakeTruth]:
    """Rows of one CoLeCT take, shape (n, 14), and its ground truth.

    ``press_speed_ratio`` is how fast the hand keeps sliding while it presses, as a fraction of its sliding speed:
    0 stands still at each site, a real hand moves at 0.05-0.7 of it (DESIGN.md, Real hands).
    """
    from scipy.spatial.transform import Rotation

    free_before, free_after = rng.uniform(0.8, 1.4), rng.uniform(0.8, 1.2)
    contact_s = duration_s * rng.uniform(0.9, 1.1) - free_before - free_after
    n = int((free_before + contact_s + free_after) * rate_hz)
    rel = np.arange(n) / rate_hz + rng.uniform(-5e-5, 5e-5, n)  # a 1 kHz clock with jitter
    c0, c1 = free_before, free_before + contact_s
    force_level = rng.normal(6.0, 0.7)
    # Compression sites are anatomical (fixed along the vein, every 2.5 cm); the take starts a few mm off.
    anatomical = 0.025 * (1.0 + np.arange(compressions))
    sites = anatomical - rng.normal(0.0, 0.003) + rng.normal(0, 0.001, compressions)
    travel = max(rng.normal(0.10, 0.012) * contact_s / 17.0, (sites[-1] if compressions else 0.0) + 0.012)
    peaks = rng.normal(24.0, 1.3, compressions)
    pause_len = rng.uniform(1.6, 2.4, compressions)
    speed = travel / (contact_s - (1.0 - press_speed_ratio) * pause_len.sum() - 1.0)
    wiggle_hz, wiggle_phase = rng.uniform(0.1, 0.3), rng.uniform(0, 2 * np.pi)
    # Progress along the line, integrated sample by sample: a human speed that drifts, stopping at each site.
    s = np.zeros(n)
    holds: list[tuple[float, float]] = []
    next_site, hold_until = 0, -1.0
    for i in range(1, n):
        dt = rel[i] - rel[i - 1]
        sliding = c0 + 0.4 < rel[i] < c1 - 0.4 and s[i - 1] < travel
        pace = 1.0 if rel[i] > hold_until else press_speed_ratio
        step = (
            speed * pace * (1.0 + 0.3 * np.sin(2 * np.pi * wiggle_hz * rel[i] + wiggle_phase)) * dt if sliding else 0.0
        )
        s[i] = min(s[i - 1] + step, travel)
        if next_site < compressions and s[i] >= sites[next_site] and rel[i] > hold_until:
            holds.append((rel[i], rel[i] + pause_len[next_site]))
            hold_until = holds[-1][1]
            next_site += 1
    ramp = _smooth_step((rel - c0) / 0.4) * (1.0 - _smooth_step((rel - (c1 - 0.4)) / 0.4))
    level = force_level * (1.0 + 0.05 * np.sin(2 * np.pi * rel / rng.uniform(4.0, 8.0)))
    force = level * ramp
    for (a, b), peak in zip(holds, peaks, strict=False):
        top = a + (b - a) * rng.uniform(0.4, 0.6)
        rise = _smooth_step((rel - a - 0.1) / (top - a - 0.1))
        fall = 1.0 - _smooth_step((rel - top) / (b - top - 0.1))
        force = force + (peak - level) * np.where(rel < top, rise, fall) * ((rel > a) & (rel < b))
    force = force + rng.normal(0.0, 0.1, n) * (ramp > 0.01)
    # Geometry: the scan line in the tracker frame at some heading; the probe is lifted in free air.
    heading = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.cos(heading), np.sin(heading), 0.0])
    origin = np.array([0.4, -0.1, 0.05]) + rng.normal(0, 0.01, 3)
    lift = 0.02 * (1.0 - _smooth_step((rel - c0 + 0.5) / 0.5)) + 0.02 * _smooth_step((rel - c1) / 0.5)
    indent = force / 2000.0  # 0.5 mm/N of tissue compression along the probe axis
    pos = origin + s[:, None] * direction + (lift - indent)[:, None] * np.array([0.0, 0.0, 1.0])
    pos = pos + rng.normal(0, 0.0002, (n, 3))
    # Probe pointing down (tcp z = -tracker z) with a small wobble; the tracker's quaternion sign is arbitrary.
    wobble = np.c_[0.03 * np.sin(rel * 0.7 + rng.uniform(0, 6)), 0.02 * np.sin(rel * 1.1), np.zeros(n)]
    rot = Rotation.from_euler("z", heading) * Rotation.from_rotvec([np.pi, 0.0, 0.0]) * Rotation.from_rotvec(wobble)
    quat = rot.as_quat()
    quat[rng.random(n) < 0.5] *= -1.0
    tracked = np.zeros(n, dtype=bool)
    tracked[::10] = True
    tracked &= rng.random(n) > 0.03  # occasional dropouts
    pose = np.c_[pos, quat]
    pose[~tracked] = 0.0
    # The HEX 12 measures the reaction: force z negative while pressing; torques in N·mm.
    wrench = np.c_[rng.normal(0, 0.2, (n, 2)), -force + 0.05, rng.normal(0, 20, (n, 2)), rng.normal(0, 5, n)]
    rows = np.c_[rel + 1.7e9, pose, wrench]  # an absolute epoch clock, as a recorder writes
    return rows, TakeTruth(c0, c1, float(travel), float(force_level), tuple(sites), tuple(peaks))


def write_take(path: Path, rows: np.ndarray) -> Path:
    """Write rows shape (n, 14) as a CoLeCT CSV."""
    np.savetxt(path, rows, delimiter=",", header=HEADER, comments="", fmt=["%.6f"] + ["%.9g"] * 13)
    return path


def make_demo_set(
    directory: Path,
    n: int,
    *,
    seed: int,
    compressions: int = 3,
    duration_s: float = 20.0,
    press_speed_ratio: tuple[float, float] = (0.0, 0.0),
) -> list[Path]:
    """Write ``n`` takes of one patient into ``directory``; returns their paths. Each take's speed while pressing
    is drawn uniformly from ``press_speed_ratio`` (a fraction of its sliding speed)."""
    rng = np.random.default_rng(seed)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        low, high = press_speed_ratio
        ratio = low if low == high else float(rng.uniform(low, high))
        rows, _ = synthesize_take(rng, compressions=compressions, duration_s=duration_s, press_speed_ratio=ratio)
        paths.append(write_take(directory / f"take_{i:02d}.csv", rows))
    return paths


def line_demonstration(seed: int, t_s: np.ndarray, force: np.ndarray, speed_m_s: np.ndarray):
    """A ``Demonstration`` sliding along x at ``speed_m_s`` (m/s, one per sample), pressing down with ``force``."""
    from sonorepro.learning import Demonstration

    n = t_s.size
    rate_hz = 1.0 / float(np.median(np.diff(t_s)))
    return Demonstration(
        t_s=t_s,
        force=force,
        wrench_force=np.c_[np.zeros((n, 2)), -force],
        wrench_torque=np.zeros((n, 3)),
        pose_t_s=t_s,
        position=np.c_[np.cumsum(speed_m_s) / rate_hz, np.zeros((n, 2))],
        orientation=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        source=None,
        sha256=f"{seed:064x}",
    )


@pytest.fixture(scope="session")
def compression_paths(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Six 12 s compression takes (short, so the whole folder stays fast)."""
    return make_demo_set(tmp_path_factory.mktemp("compression"), 6, seed=7, compressions=2, duration_s=12.0)


@pytest.fixture(scope="session")
def compression_demos(compression_paths: list[Path]):
    from sonorepro.learning import load_demonstration

    return [load_demonstration(p) for p in compression_paths]


@pytest.fixture
def take_rows() -> np.ndarray:
    """One 6 s take without compression, as CSV rows."""
    rows, _ = synthesize_take(np.random.default_rng(3), compressions=0, duration_s=6.0)
    return rows
