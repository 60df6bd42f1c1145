"""Fixtures of the live-view tests: one started LiveView per module (loading the UR5e meshes is the slow part)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest

from sonorepro.live import LiveView


@dataclass
class Sample:
    """A control tick shaped like ``sonorepro.control.loop.Telemetry`` (the fields the live view reads)."""

    t_ns: int
    contact_force_n: float = 5.0
    target_force_n: float = 5.5
    target_std_n: float = 0.4
    progress: float = 0.0
    tcp_position: np.ndarray = field(default_factory=lambda: np.array([0.45, 0.0, 0.10]))
    tcp_orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0, 0.0]))
    joint_positions: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0]))


def wait_until(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Wait for the render thread (a deadline so a broken view fails instead of hanging; not a speed check)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("the live view did not render within the deadline")
        time.sleep(0.01)


@pytest.fixture(scope="module")
def live() -> Iterator[LiveView]:
    view = LiveView(port=0)
    view.start()
    try:
        yield view
    finally:
        view.stop()


@pytest.fixture
def sample() -> type[Sample]:
    """The telemetry sample class (a fixture: test modules cannot import conftest under --import-mode=importlib)."""
    return Sample


@pytest.fixture(name="wait_until")
def wait_until_fixture() -> Callable[..., None]:
    return wait_until
