"""What a recording holds once read: one array-backed dataclass per stream, and the ``Recording`` that bundles them.

Every stream has ``t_ns`` shape (n,) int64: the monotonic time stamp (ns) of each sample, strictly increasing.
Frames, units and quaternion order follow docs/CONVENTIONS.md (metres, newtons, N·m, ``wxyz``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonorepro.recording.errors import RecordingError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def _span(t_ns: IntArray) -> tuple[int, int] | None:
    return (int(t_ns[0]), int(t_ns[-1])) if t_ns.size else None


@dataclass(frozen=True)
class WrenchStream:
    """Force/torque samples: ``force`` and ``torque`` shape (n, 3) in N and N·m, expressed in ``frame``
    (``"sensor"`` for a hand-held demonstration, see metadata ``force_sign``)."""

    t_ns: IntArray
    force: FloatArray
    torque: FloatArray
    frame: str

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass(frozen=True)
class PoseStream:
    """Tracked probe poses: ``position`` (n, 3) m, ``orientation`` (n, 4) unit ``wxyz``; ``valid`` (n,) is False
    where the tracker had lost the probe (those rows are not measurements and may hold NaN)."""

    t_ns: IntArray
    position: FloatArray
    orientation: FloatArray
    valid: BoolArray
    frame: str

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass(frozen=True)
class RobotStream:
    """Robot state during a replay, in ``base``: TCP pose (n, 3) m and (n, 4) ``wxyz``, the external wrench on the
    TCP (n, 3) N and (n, 3) N·m, joint angles (n, 6) rad and the controller mode (n,) str
    (``sonorepro.hardware.interfaces.RobotMode`` values)."""

    t_ns: IntArray
    tcp_position: FloatArray
    tcp_orientation: FloatArray
    tcp_force: FloatArray
    tcp_torque: FloatArray
    joint_positions: FloatArray
    mode: NDArray[np.str_]

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass(frozen=True)
class ControlStream:
    """What the control loop saw and commanded each tick: measured ``contact_force`` (n,) N (+pressing), the
    model's ``target_force`` and ``target_std`` (n,) N, scan ``progress`` (n,) in [0, 1], and the commanded TCP
    pose ``commanded_position`` (n, 3) m and ``commanded_orientation`` (n, 4) ``wxyz`` in ``base``."""

    t_ns: IntArray
    contact_force: FloatArray
    target_force: FloatArray
    target_std: FloatArray
    progress: FloatArray
    commanded_position: FloatArray
    commanded_orientation: FloatArray

    def __len__(self) -> int:
        return int(self.t_ns.size)


class ImageStream:
    """Ultrasound frames, stored losslessly as PNG and decoded on demand.

    ``t_ns`` shape (f,); ``mm_per_pixel`` shape (2,) = (row spacing, column spacing) in mm (NaN when the recording
    has no frames); ``frame(i)`` decodes one frame, ``frames`` decodes all of them once, shape (f, rows, cols)
    uint8, and keeps the result.
    """

    __slots__ = ("_decoded", "_encoded", "mm_per_pixel", "shape", "t_ns")

    def __init__(
        self,
        t_ns: IntArray,
        encoded: tuple[bytes, ...],
        mm_per_pixel: FloatArray,
        shape: tuple[int, int] | None,
    ) -> None:
        if len(encoded) != t_ns.size:
            raise ValueError(f"expected {t_ns.size} encoded frames, got {len(encoded)}")
        self.t_ns = t_ns
        self.mm_per_pixel = mm_per_pixel
        self.shape = shape
        self._encoded = encoded
        self._decoded: NDArray[np.uint8] | None = None

    def __len__(self) -> int:
        return int(self.t_ns.size)

    def frame(self, index: int) -> NDArray[np.uint8]:
        """Frame ``index`` as uint8 shape (rows, cols), decoded now (nothing else is decoded)."""
        if self._decoded is not None:
            return self._decoded[index]
        from sonorepro.recording.messages import decode_png

        return decode_png(self._encoded[index], self.shape)

    def iter_frames(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """``(t_ns, frame)`` pairs, oldest first, each decoded as it is reached."""
        for i in range(len(self)):
            yield int(self.t_ns[i]), self.frame(i)

    @property
    def frames(self) -> NDArray[np.uint8]:
        """Every frame, shape (f, rows, cols) uint8 (shape (0, 0, 0) when there is none)."""
        if self._decoded is None:
            if self.shape is None:
                self._decoded = np.zeros((0, 0, 0), dtype=np.uint8)
            else:
                stack = np.empty((len(self), *self.shape), dtype=np.uint8)
                for i in range(len(self)):
                    stack[i] = self.frame(i)
                self._decoded = stack
        return self._decoded

    @property
    def encoded_bytes(self) -> int:
        """Total size of the stored PNG data (bytes)."""
        return sum(len(e) for e in self._encoded)


@dataclass(frozen=True)
class RecordingEvent:
    """A discrete event at ``t_ns``: a safety event, a phase mark, an operator action. ``data`` is JSON-like."""

    t_ns: int
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    """One recording (a demonstration or a follow-up scan) read back from its MCAP file.

    ``metadata`` holds the string keys written at start (``kind``, ``patient``, ``scenario``, ``source``,
    ``wrench_frame``, ``created_utc`` ...); ``recovered`` is True for a file rebuilt by ``recover_recording``
    after a crash, whose metadata then also gives ``valid_duration_s``.
    """

    path: Path
    metadata: dict[str, str]
    recovered: bool
    wrench: WrenchStream
    pose: PoseStream
    images: ImageStream
    robot: RobotStream
    control: ControlStream
    events: list[RecordingEvent]

    def _spans(self) -> list[tuple[int, int]]:
        spans = [_span(s.t_ns) for s in (self.wrench, self.pose, self.images, self.robot, self.control)]
        if self.events:
            spans.append((self.events[0].t_ns, self.events[-1].t_ns))
        return [s for s in spans if s is not None]

    @property
    def start_ns(self) -> int | None:
        """Earliest time stamp over all streams and events (ns), None for an empty recording."""
        spans = self._spans()
        return min(s[0] for s in spans) if spans else None

    @property
    def end_ns(self) -> int | None:
        """Latest time stamp over all streams and events (ns), None for an empty recording."""
        spans = self._spans()
        return max(s[1] for s in spans) if spans else None

    @property
    def duration_s(self) -> float:
        """Valid span over all streams and events (s): latest minus earliest time stamp, 0 when empty."""
        start, end = self.start_ns, self.end_ns
        return 0.0 if start is None or end is None else (end - start) * 1e-9

    def require(self, *streams: str) -> None:
        """Raise ``RecordingError`` naming the first of ``streams`` (e.g. ``"wrench", "pose"``) that is empty."""
        for name in streams:
            stream = getattr(self, name, None)
            if stream is None:
                raise ValueError(f"unknown stream {name!r}; use wrench, pose, images, robot, control or events")
            if len(stream) == 0:
                raise RecordingError(f"recording {self.path} has no {name} samples; it cannot be used for this")
