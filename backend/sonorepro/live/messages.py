"""What the live view is fed and what it reports: typed, so the control loop and the scene cannot drift.

Frames and units (docs/CONVENTIONS.md): positions in metres in the UR ``base`` frame, quaternions ``wxyz``, forces
in newtons with contact force positive while pressing, joint angles in radians in UR order (base to wrist 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
#: Which meshes of the URDF draw the arm (``sonorepro.live.scene`` says why the collision ones are the default).
RobotMeshes = Literal["collision", "visual"]


class LiveTelemetry(Protocol):
    """One sample as the live view reads it; ``sonorepro.control.loop.Telemetry`` satisfies it.

    The real robot and the simulated one produce the same object, so the view cannot tell them apart. A hand-held
    take (a live recording) has no robot and no model: ``joint_positions`` is None (the arm is hidden), and so are
    ``target_force_n`` and ``target_std_n`` (the plot shows the measured force only).
    """

    @property
    def t_ns(self) -> int: ...
    @property
    def contact_force_n(self) -> float: ...
    @property
    def target_force_n(self) -> float | None: ...
    @property
    def target_std_n(self) -> float | None: ...
    @property
    def progress(self) -> float: ...
    @property
    def tcp_position(self) -> ArrayLike:  # (3,) m, base frame
        ...
    @property
    def tcp_orientation(self) -> ArrayLike:  # (4,) wxyz, tcp z = probe axis into the patient
        ...
    @property
    def joint_positions(self) -> ArrayLike | None:  # (6,) rad, or None for a hand-held probe
        ...


@dataclass(frozen=True)
class ProbeSample:
    """A hand-held probe as the live view reads it (a :class:`LiveTelemetry` without robot or model).

    Parameters
    ----------
    t_ns : int
        Sample time, nanoseconds on the recording's clock.
    contact_force_n : float
        Contact force along the probe axis, N, positive while pressing.
    progress : float
        Fraction 0..1 of the planned sweep covered.
    tcp_position : ndarray, shape (3,), metres
        Probe tip in ``base``.
    tcp_orientation : ndarray, shape (4,)
        Probe orientation in ``base``, wxyz, z along the probe axis into the patient.
    """

    t_ns: int
    contact_force_n: float
    progress: float
    tcp_position: FloatArray
    tcp_orientation: FloatArray
    target_force_n: float | None = None
    target_std_n: float | None = None
    joint_positions: FloatArray | None = None


class LiveViewError(ValueError):
    """A bad argument to the live view (unsafe bind address, malformed plan, malformed frame)."""


@dataclass(frozen=True)
class ScenePlan:
    """The scan as planned: the tcp path and the patient's surface.

    Parameters
    ----------
    path_m : ndarray, shape (n, 3), metres
        Planned probe-tip positions in ``base`` from start to end point (n >= 2).
    surface_z_m : float
        Height of the patient's surface plane in ``base`` (its normal is +z).
    surface_size_m : tuple of float
        Extent (x, y) of the drawn tissue block, centred under the path.
    """

    path_m: FloatArray
    surface_z_m: float
    surface_size_m: tuple[float, float] = (0.30, 0.20)

    def __post_init__(self) -> None:
        path = np.asarray(self.path_m, dtype=float)
        if path.ndim != 2 or path.shape[0] < 2 or path.shape[1] != 3 or not np.all(np.isfinite(path)):
            raise LiveViewError(f"path_m must be finite with shape (n >= 2, 3), got shape {path.shape}")
        if not np.isfinite(self.surface_z_m):
            raise LiveViewError(f"surface_z_m must be finite, got {self.surface_z_m}")
        if min(self.surface_size_m) <= 0:
            raise LiveViewError(f"surface_size_m must be positive, got {self.surface_size_m}")
        object.__setattr__(self, "path_m", path)

    @staticmethod
    def straight(start_m: ArrayLike, end_m: ArrayLike, surface_z_m: float, n: int = 50) -> ScenePlan:
        """A straight path from ``start_m`` (3,) to ``end_m`` (3,), ``n`` points."""
        start, end = np.asarray(start_m, dtype=float), np.asarray(end_m, dtype=float)
        return ScenePlan(np.linspace(start, end, n), surface_z_m)


@dataclass(frozen=True)
class LiveStats:
    """Counters since start: samples and frames published, shown, and dropped because a newer one came first."""

    states_published: int
    states_shown: int
    states_dropped: int
    frames_published: int
    frames_shown: int
    frames_dropped: int
    clients: int
