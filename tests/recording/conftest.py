"""Shared test data for the recording tests: a small synthetic recording with every stream, kept in memory so
each test can compare what it reads against exactly what went in."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sonorepro.geometry import normalize
from sonorepro.recording import RecordingWriter

METADATA = {"kind": "demonstration", "patient": "PX-0001", "scenario": "compression", "source": "sim"}


@dataclass
class Written:
    """What a test wrote, stream by stream, as the arrays a reader must give back."""

    wrench_t: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    pose_t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    valid: np.ndarray
    image_t: np.ndarray
    frames: np.ndarray
    robot_t: np.ndarray
    robot_values: np.ndarray  # (n, 19): position 3, wxyz 4, force 3, torque 3, joints 6
    modes: list[str]
    control_t: np.ndarray
    control_values: np.ndarray  # (n, 11): contact, target, std, progress, position 3, wxyz 4
    events: list[tuple[int, str, dict]]


def make_streams(seconds: float = 0.5, seed: int = 0) -> Written:
    """Deterministic random streams: wrench 1 kHz, pose 120 Hz (every 7th invalid), images 25 fps 32x40,
    robot 500 Hz, control 500 Hz, a few events."""
    rng = np.random.default_rng(seed)
    n_w, n_p, n_i, n_r = int(1000 * seconds), int(120 * seconds), int(25 * seconds), int(500 * seconds)
    base = 10_000_000_000
    pose_valid = np.arange(n_p) % 7 != 3
    position = rng.normal(size=(n_p, 3)) * 0.1
    position[~pose_valid] = np.nan  # a lost frame carries no measurement
    robot = np.concatenate(
        [rng.normal(size=(n_r, 3)), normalize(rng.normal(size=(n_r, 4))), rng.normal(size=(n_r, 12))], axis=1
    )
    control = np.concatenate(
        [
            rng.normal(size=(n_r, 3)),
            rng.uniform(size=(n_r, 1)),
            rng.normal(size=(n_r, 3)),
            normalize(rng.normal(size=(n_r, 4))),
        ],
        axis=1,
    )
    control[:, 2] = np.abs(control[:, 2])
    return Written(
        wrench_t=base + np.arange(n_w, dtype=np.int64) * 1_000_000 + rng.integers(0, 1000, n_w),
        force=rng.normal(size=(n_w, 3)) * 5,
        torque=rng.normal(size=(n_w, 3)) * 0.1,
        pose_t=base + np.arange(n_p, dtype=np.int64) * 8_333_333,
        position=position,
        orientation=normalize(rng.normal(size=(n_p, 4))),
        valid=pose_valid,
        image_t=base + np.arange(n_i, dtype=np.int64) * 40_000_000,
        frames=rng.integers(0, 256, size=(n_i, 32, 40), dtype=np.uint8),
        robot_t=base + np.arange(n_r, dtype=np.int64) * 2_000_000,
        robot_values=robot,
        modes=["running" if i % 50 else "idle" for i in range(n_r)],
        control_t=base + np.arange(n_r, dtype=np.int64) * 2_000_000 + 1,
        control_values=control,
        events=[(base, "phase", {"name": "contact"}), (base, "safety", {"force_n": 35.5, "limit": [1, 2]})],
    )


def write_all(writer: RecordingWriter, w: Written) -> None:
    """Write every sample of ``w`` in time order across streams, as a live capture would."""
    items: list[tuple[int, int, int]] = []
    for kind, times in enumerate([w.wrench_t, w.pose_t, w.image_t, w.robot_t, w.control_t]):
        items += [(int(t), kind, i) for i, t in enumerate(times)]
    items.sort()
    for t, kind, i in items:
        if kind == 0:
            writer.write_wrench(t, w.force[i], w.torque[i], "sensor")
        elif kind == 1:
            writer.write_pose(t, w.position[i], w.orientation[i], bool(w.valid[i]))
        elif kind == 2:
            writer.write_image(t, w.frames[i], (0.15625, 0.1484375))
        elif kind == 3:
            v = w.robot_values[i]
            writer.write_robot(t, v[0:3], v[3:7], v[7:10], v[10:13], v[13:19], w.modes[i])
        else:
            v = w.control_values[i]
            writer.write_control(
                t,
                contact_force=v[0],
                target_force=v[1],
                target_std=v[2],
                progress=v[3],
                commanded_position=v[4:7],
                commanded_orientation_wxyz=v[7:11],
            )
    for t, kind, data in w.events:
        writer.write_event(t, kind, data)


@pytest.fixture
def metadata() -> dict[str, str]:
    return dict(METADATA)


@pytest.fixture(name="write_all")
def write_all_fixture():
    """The ``write_all`` helper (pytest's importlib mode keeps conftest out of ``import``)."""
    return write_all


@pytest.fixture(name="make_streams")
def make_streams_fixture():
    return make_streams


@pytest.fixture
def written() -> Written:
    return make_streams()


@pytest.fixture
def closed_recording(tmp_path: Path, written: Written) -> Path:
    path = tmp_path / "demo.mcap"
    with RecordingWriter(path, METADATA, chunk_bytes=8192) as writer:
        write_all(writer, written)
    return path
