"""Read what the metrics need out of recordings (``sonorepro.recording``) and demonstrations (``sonorepro.learning``).

Force sources of a ``Recording``, in order of preference:

1. the control stream's ``contact_force`` (what the controller measured along the probe axis, +pressing: a scan);
2. the robot stream's ``tcp_force``, the wrench the environment exerts on the TCP in ``base``, projected on the
   probe axis and negated (the patient pushes the probe back out along -z_tcp);
3. the wrench stream, in the probe frame (``"sensor"`` or ``"tcp"``, z along the probe axis), negated unless the
   recording's metadata says ``force_sign = "contact"`` (the rule of ``sonorepro.learning.from_recording``: the HEX
   12 and the simulator measure the reaction).

A ``Demonstration`` already carries its contact force (``t_s``, ``force``) and its frames (``image_t_s``,
``images``) on one clock and is used as it is. A recording's times stay on its own clock (ns stamps as seconds).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonorepro.geometry import rotate
from sonorepro.learning.demonstration import Demonstration
from sonorepro.metrics.errors import MetricsError, MissingImagesError
from sonorepro.metrics.trace import ForceTrace
from sonorepro.recording import Recording

PROBE_FRAMES = ("sensor", "tcp")
"""Wrench frames whose z axis is the probe axis (docs/CONVENTIONS.md)."""


def _size(stream: Any) -> int:
    return int(np.asarray(stream.t_ns).size)


def seconds(t_ns: Any) -> NDArray[np.float64]:
    """Integer nanosecond stamps shape (n,) as float seconds on the same clock."""
    return np.asarray(t_ns, dtype=np.int64).astype(np.float64) * 1e-9


def _probe_axis(orientation_wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit probe axis (tcp z) in the parent frame, shape (n, 3), for orientations shape (n, 4) wxyz."""
    return rotate(orientation_wxyz, np.array([0.0, 0.0, 1.0]))


def recording_force_trace(recording: Recording) -> ForceTrace:
    """Contact force (+pressing, N) of a recording on its own clock, from the best stream it has (module doc).

    Raises
    ------
    MetricsError
        The recording has no force stream, or only a wrench stream in another frame or of unknown sign.
    """
    control = recording.control
    if _size(control) >= 2:
        return ForceTrace.from_ns(control.t_ns, control.contact_force)
    robot = recording.robot
    if _size(robot) >= 2:
        axis = _probe_axis(np.asarray(robot.tcp_orientation, dtype=np.float64))
        on_tcp = np.einsum("ij,ij->i", np.asarray(robot.tcp_force, dtype=np.float64), axis).astype(np.float64)
        return ForceTrace.from_ns(robot.t_ns, -on_tcp)
    wrench = recording.wrench
    if _size(wrench) >= 2:
        if wrench.frame not in PROBE_FRAMES:
            raise MetricsError(
                f"the wrench stream is in frame {wrench.frame!r}; force metrics need it in the probe frame "
                f"({' or '.join(PROBE_FRAMES)}), or a control or robot stream"
            )
        sign = recording.metadata.get("force_sign", "reaction")
        if sign not in ("reaction", "contact"):
            raise MetricsError(
                f"recording metadata force_sign is {sign!r}; it must be 'reaction' (sensor pushes back: force z "
                "negative while pressing) or 'contact' (+pressing) for the contact force to be read"
            )
        fz = np.asarray(wrench.force, dtype=np.float64)[:, 2]
        return ForceTrace.from_ns(wrench.t_ns, -fz if sign == "reaction" else fz)
    raise MetricsError("the recording has no control, robot or wrench samples to read a contact force from")


ForceSource = ForceTrace | Demonstration | Recording
"""Anything a contact force can be read from."""


def as_force_trace(source: ForceSource) -> ForceTrace:
    """A ``ForceTrace`` from a trace, a ``Demonstration`` (its ``t_s``, ``force``) or a ``Recording``."""
    if isinstance(source, ForceTrace):
        return source
    if isinstance(source, Demonstration):
        return ForceTrace(np.asarray(source.t_s, dtype=np.float64), np.asarray(source.force, dtype=np.float64))
    return recording_force_trace(source)


def probe_positions(
    source: Demonstration | Recording,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[Any]]:
    """Probe poses ``(t_s (n,), position (n, 3) m, orientation (n, 4) wxyz)`` on the clock of ``as_force_trace``.

    A demonstration's tracked poses; for a recording the robot's TCP (a scan), else the tracker's valid rows.
    Raises ``MetricsError`` when there are fewer than two poses.
    """
    if isinstance(source, Demonstration):
        if np.asarray(source.pose_t_s).size < 2:
            raise MetricsError("the demonstration has fewer than 2 tracked poses to place sites along the scan")
        return (
            np.asarray(source.pose_t_s, dtype=np.float64),
            np.asarray(source.position, dtype=np.float64),
            np.asarray(source.orientation, dtype=np.float64),
        )
    recording = source
    robot = recording.robot
    if _size(robot) >= 2:
        return (
            seconds(robot.t_ns),
            np.asarray(robot.tcp_position, dtype=np.float64),
            np.asarray(robot.tcp_orientation, dtype=np.float64),
        )
    pose = recording.pose
    if _size(pose) >= 2:
        valid = np.asarray(pose.valid).astype(bool)
        if np.count_nonzero(valid) >= 2:
            return (
                seconds(pose.t_ns)[valid],
                np.asarray(pose.position, dtype=np.float64)[valid],
                np.asarray(pose.orientation, dtype=np.float64)[valid],
            )
    raise MetricsError("the recording has no robot or valid tracker poses to locate compression sites along the scan")


def along_scan_mm(
    t_s: NDArray[np.float64],
    position: NDArray[np.float64],
    orientation: NDArray[Any],
    start_s: float,
    end_s: float,
    at_s: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Distance along the scan (mm) at times ``at_s`` (m,), from the probe position at contact start ``start_s``.

    The scan direction is the straight line from the position at contact start to the one at contact end, with
    its component along the probe axis removed (indentation under a press is not progress along the scan).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Pose times on the recording clock, s (increasing).
    position : ndarray, shape (n, 3)
        Probe positions, m.
    orientation : ndarray, shape (n, 4)
        Probe orientations, wxyz.
    start_s, end_s : float
        Contact start and end on the recording clock, s.
    at_s : ndarray, shape (m,)
        Times to locate, s.

    Returns
    -------
    ndarray, shape (m,)
        Distance along the scan in mm (0 for a scan that did not travel).
    """

    def at(times: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([np.interp(times, t_s, position[:, k]) for k in range(3)], axis=-1)

    start, end = at(np.array([start_s]))[0], at(np.array([end_s]))[0]
    axis = _probe_axis(orientation[[int(np.clip(np.searchsorted(t_s, start_s), 0, t_s.size - 1))]])[0]
    travel = end - start
    travel -= np.dot(travel, axis) * axis
    length = float(np.linalg.norm(travel))
    if length < 1e-3:  # under 1 mm of travel: a stationary exam, every site is at its start
        return np.zeros(np.shape(at_s))
    return np.asarray((at(np.asarray(at_s, dtype=np.float64)) - start) @ (travel / length) * 1e3, dtype=np.float64)


def frame_at(images: Any, index: int) -> NDArray[np.uint8]:
    """Frame ``index`` of an ``ImageStream``, uint8 shape (rows, cols), decoding only that frame."""
    return np.asarray(images.frame(index), dtype=np.uint8)


def image_source(source: Demonstration | Recording, what: str) -> tuple[NDArray[np.float64], Any]:
    """Frame times (s, shape (f,)) on the clock of ``as_force_trace(source)``, and the image stream.

    Raises
    ------
    MissingImagesError
        The source has no ultrasound frames (a CoLeCT CSV, a recording made without images).
    """
    if isinstance(source, Demonstration):
        t_s, images = source.image_t_s, source.images
    else:
        images = source.images
        t_s = seconds(images.t_ns) if images is not None else None
    if t_s is None or images is None or np.asarray(t_s).size == 0:
        raise MissingImagesError(
            f"the {what} has no ultrasound frames; image similarity needs recordings made with images"
        )
    return np.asarray(t_s, dtype=np.float64), images
