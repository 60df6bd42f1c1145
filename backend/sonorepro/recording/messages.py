"""The on-disk message layouts: one MCAP channel per stream, ROS 2 message types in CDR encoding.

Why ROS 2 CDR: it is a compact binary layout (a 1 kHz wrench sample is 76 bytes, packed by one precompiled
``struct`` call), its schemas (``ros2msg`` text) travel inside the file, and common robotics viewers
(Foxglove, PlotJuggler, ``ros2 bag``) decode it without our code. Standard types are used where they fit
(``geometry_msgs/msg/WrenchStamped``, ``sensor_msgs/msg/CompressedImage`` with PNG, which such viewers display);
our own types under ``sonorepro_msgs/msg/`` carry what no standard type holds (tracking validity, controller mode,
force targets). Events carry free-form data, so their channel is JSON with a JSON Schema.

Quaternions are ``wxyz`` everywhere in sonorepro but ROS orders the fields ``x, y, z, w``: the reordering happens
here and only here (``pose_to_ros`` / ``ros_pose_to_ours``). The MCAP log time of every message is the sample's
monotonic time stamp (ns); the ROS header stamp repeats it for viewers.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonorepro.recording._cdr import ENCAPSULATION, CdrReader, float_rows, layout, string_at
from sonorepro.recording.errors import RecordingError

WRENCH_TOPIC = "/wrench"
POSE_TOPIC = "/pose"
IMAGE_TOPIC = "/ultrasound"
ROBOT_TOPIC = "/robot"
CONTROL_TOPIC = "/control"
EVENT_TOPIC = "/events"

METADATA_NAME = "sonorepro"
MCAP_PROFILE = "ros2"
IMAGE_FORMAT = "png"
# Channel metadata key under which the ultrasound channel states its pixel spacing "row_mm,col_mm".
MM_PER_PIXEL_KEY = "mm_per_pixel"

_SEPARATOR = "=" * 80

_DEPENDENCIES: dict[str, str] = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Wrench": "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
}


def _ros2msg(body: str, *dependencies: str) -> bytes:
    """A ``ros2msg`` schema: the message body, then each nested type after a separator line, as rosbag2 writes."""
    parts = [body.strip()]
    for name in dependencies:
        parts.append(f"{_SEPARATOR}\nMSG: {name}\n{_DEPENDENCIES[name]}")
    return ("\n".join(parts) + "\n").encode("utf-8")


@dataclass(frozen=True)
class StreamSpec:
    """One channel: its topic, schema name, schema encoding, schema text and message encoding."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema: bytes
    message_encoding: str


_HEADER_DEPS = ("std_msgs/Header", "builtin_interfaces/Time")
_POSE_DEPS = ("geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion")
_WRENCH_DEPS = ("geometry_msgs/Wrench", "geometry_msgs/Vector3")

WRENCH_SPEC = StreamSpec(
    WRENCH_TOPIC,
    "geometry_msgs/msg/WrenchStamped",
    "ros2msg",
    _ros2msg("std_msgs/Header header\ngeometry_msgs/Wrench wrench", *_HEADER_DEPS, *_WRENCH_DEPS),
    "cdr",
)
POSE_SPEC = StreamSpec(
    POSE_TOPIC,
    "sonorepro_msgs/msg/TrackedPose",
    "ros2msg",
    _ros2msg(
        "# A tracker sample; valid is false when the tracker had lost the probe (then the pose is not a measurement)\n"
        "std_msgs/Header header\ngeometry_msgs/Pose pose\nbool valid",
        *_HEADER_DEPS,
        *_POSE_DEPS,
    ),
    "cdr",
)
IMAGE_SPEC = StreamSpec(
    IMAGE_TOPIC,
    "sensor_msgs/msg/CompressedImage",
    "ros2msg",
    _ros2msg("std_msgs/Header header\nstring format\nuint8[] data", *_HEADER_DEPS),
    "cdr",
)
ROBOT_SPEC = StreamSpec(
    ROBOT_TOPIC,
    "sonorepro_msgs/msg/RobotState",
    "ros2msg",
    _ros2msg(
        "# Robot state in frame base: TCP pose, external wrench on the TCP (N, N m), joint angles (rad), mode\n"
        "std_msgs/Header header\ngeometry_msgs/Pose tcp_pose\ngeometry_msgs/Wrench tcp_wrench\n"
        "float64[6] joint_positions\nstring mode",
        *_HEADER_DEPS,
        *_POSE_DEPS,
        *_WRENCH_DEPS,
    ),
    "cdr",
)
CONTROL_SPEC = StreamSpec(
    CONTROL_TOPIC,
    "sonorepro_msgs/msg/ControlState",
    "ros2msg",
    _ros2msg(
        "# One control tick: measured contact force (N, +pressing), model target and its std (N),\n"
        "# scan progress (0..1) and the commanded TCP pose in base\n"
        "std_msgs/Header header\nfloat64 contact_force\nfloat64 target_force\nfloat64 target_std\n"
        "float64 progress\ngeometry_msgs/Pose commanded_pose",
        *_HEADER_DEPS,
        *_POSE_DEPS,
    ),
    "cdr",
)
EVENT_SPEC = StreamSpec(
    EVENT_TOPIC,
    "sonorepro.RecordingEvent",
    "jsonschema",
    json.dumps(
        {
            "title": "sonorepro.RecordingEvent",
            "description": "A discrete event: safety event, phase mark or operator action",
            "type": "object",
            "properties": {
                "t_ns": {"type": "integer", "description": "monotonic time stamp (ns)"},
                "kind": {"type": "string"},
                "data": {"type": "object"},
            },
            "required": ["t_ns", "kind", "data"],
        }
    ).encode("utf-8"),
    "json",
)

ALL_SPECS = (WRENCH_SPEC, POSE_SPEC, IMAGE_SPEC, ROBOT_SPEC, CONTROL_SPEC, EVENT_SPEC)
SPEC_BY_TOPIC = {spec.topic: spec for spec in ALL_SPECS}

# ROS pose 7-vector [px, py, pz, qx, qy, qz, qw] -> ours [px, py, pz, qw, qx, qy, qz].
_POSE_FROM_ROS = np.array([0, 1, 2, 6, 3, 4, 5])


Floats = tuple[float, ...]
_STAMP = (("i32", 1), ("u32", 1))


def _stamp(t_ns: int) -> tuple[int, int]:
    """ROS ``builtin_interfaces/Time`` (sec, nanosec) of a nanosecond time stamp."""
    return divmod(t_ns, 1_000_000_000)


def _cdr_string(text: str) -> tuple[int, bytes]:
    """The (length including NUL, bytes) pair a CDR string packs from."""
    raw = text.encode("utf-8")
    return len(raw) + 1, raw


def _skip_header(reader: CdrReader) -> str:
    reader.int32()
    reader.uint32()
    return reader.string()


def pose_to_ros(position: Floats, orientation_wxyz: Floats) -> Floats:
    """``(px, py, pz, qx, qy, qz, qw)`` for a ``geometry_msgs/Pose`` from position (3,) and ``wxyz`` (4,)."""
    w, x, y, z = orientation_wxyz
    return (*position, x, y, z, w)


def encode_wrench(t_ns: int, frame: str, force: Floats, torque: Floats) -> bytes:
    """CDR ``geometry_msgs/msg/WrenchStamped``."""
    n, raw = _cdr_string(frame)
    return layout((*_STAMP, ("str", n), ("f64", 6))).pack(ENCAPSULATION, *_stamp(t_ns), n, raw, *force, *torque)


def _fixed_layout(messages: Sequence[bytes], topic: str, float_count: int, tail: int | None) -> tuple[str, int]:
    """Header frame id and offset of the float64 block shared by every message of a stream.

    ``tail`` is the exact number of bytes after the floats (None: variable, at least a CDR string). Every message
    must carry the same frame id: the writer guarantees it, so anything else is corruption.
    """
    reader = CdrReader(messages[0])
    frame = _skip_header(reader)
    offset = reader.offset_aligned(8)
    prefix = {m[:4] + m[12:offset] for m in messages}  # encapsulation, then frame id and padding after the stamp
    end = offset + 8 * float_count
    if len(prefix) != 1:
        raise RecordingError(f"{topic}: messages disagree on their frame id; the file is corrupt")
    sizes = {len(m) for m in messages}
    if (tail is not None and sizes != {end + tail}) or (tail is None and min(sizes) < end + 5):
        raise RecordingError(f"{topic}: message of unexpected size {sorted(sizes)}; the file is corrupt")
    return frame, offset


def decode_wrench_stream(messages: Sequence[bytes]) -> tuple[str | None, NDArray[np.float64]]:
    """``(frame, rows)`` of ``WrenchStamped`` messages: rows (n, 6) = force, torque (frame None when empty)."""
    if not messages:
        return None, np.zeros((0, 6))
    frame, offset = _fixed_layout(messages, WRENCH_TOPIC, 6, 0)
    return frame, float_rows(messages, offset, 6)


def encode_pose(t_ns: int, frame: str, position: Floats, orientation_wxyz: Floats, valid: bool) -> bytes:
    """CDR ``sonorepro_msgs/msg/TrackedPose``."""
    n, raw = _cdr_string(frame)
    return layout((*_STAMP, ("str", n), ("f64", 7), ("bool", 1))).pack(
        ENCAPSULATION, *_stamp(t_ns), n, raw, *pose_to_ros(position, orientation_wxyz), valid
    )


def decode_pose_stream(
    messages: Sequence[bytes],
) -> tuple[str | None, NDArray[np.float64], NDArray[np.bool_]]:
    """``(frame, ros pose rows (n, 7), valid (n,))`` of ``TrackedPose`` messages."""
    if not messages:
        return None, np.zeros((0, 7)), np.zeros(0, dtype=bool)
    frame, offset = _fixed_layout(messages, POSE_TOPIC, 7, 1)
    flag = offset + 56
    valid = np.frombuffer(b"".join([m[flag : flag + 1] for m in messages]), dtype=np.uint8) != 0
    return frame, float_rows(messages, offset, 7), valid


def encode_image(t_ns: int, png: bytes) -> bytes:
    """CDR ``sensor_msgs/msg/CompressedImage`` holding PNG bytes (frame id ``probe``: the transducer face)."""
    n, raw = _cdr_string("probe")
    nf, raw_format = _cdr_string(IMAGE_FORMAT)
    fields = (*_STAMP, ("str", n), ("str", nf), ("bytes", len(png)))
    return layout(fields).pack(ENCAPSULATION, *_stamp(t_ns), n, raw, nf, raw_format, len(png), png)


def decode_image(data: bytes) -> bytes:
    """The PNG bytes of a ``CompressedImage``; raises ``RecordingError`` for any other image format."""
    r = CdrReader(data)
    _skip_header(r)
    image_format = r.string()
    if image_format != IMAGE_FORMAT:
        raise RecordingError(f"ultrasound frame has format {image_format!r}; sonorepro recordings store png")
    return r.uint8_sequence()


def encode_robot(
    t_ns: int, position: Floats, orientation_wxyz: Floats, force: Floats, torque: Floats, joints: Floats, mode: str
) -> bytes:
    """CDR ``sonorepro_msgs/msg/RobotState`` (frame ``base``)."""
    n, raw = _cdr_string("base")
    nm, raw_mode = _cdr_string(mode)
    values = (*pose_to_ros(position, orientation_wxyz), *force, *torque, *joints)
    return layout((*_STAMP, ("str", n), ("f64", 19), ("str", nm))).pack(
        ENCAPSULATION, *_stamp(t_ns), n, raw, *values, nm, raw_mode
    )


def decode_robot_stream(messages: Sequence[bytes]) -> tuple[NDArray[np.float64], list[str]]:
    """``(rows (n, 19): ros pose 7, wrench 6, joints 6; modes)`` of ``RobotState`` messages."""
    if not messages:
        return np.zeros((0, 19)), []
    _, offset = _fixed_layout(messages, ROBOT_TOPIC, 19, None)
    mode_at = offset + 19 * 8
    return float_rows(messages, offset, 19), [string_at(m, mode_at) for m in messages]


def encode_control(t_ns: int, scalars: Floats, position: Floats, orientation_wxyz: Floats) -> bytes:
    """CDR ``sonorepro_msgs/msg/ControlState``: scalars are (contact, target, target_std, progress)."""
    n, raw = _cdr_string("base")
    return layout((*_STAMP, ("str", n), ("f64", 11))).pack(
        ENCAPSULATION, *_stamp(t_ns), n, raw, *scalars, *pose_to_ros(position, orientation_wxyz)
    )


def decode_control_stream(messages: Sequence[bytes]) -> NDArray[np.float64]:
    """Rows (n, 11) of ``ControlState`` messages: contact, target, target_std, progress, then the ros pose."""
    if not messages:
        return np.zeros((0, 11))
    _, offset = _fixed_layout(messages, CONTROL_TOPIC, 11, 0)
    return float_rows(messages, offset, 11)


def encode_event(t_ns: int, kind: str, data: dict[str, Any]) -> bytes:
    """JSON event; ``allow_nan=False`` so the file stays valid JSON for every reader."""
    return json.dumps({"t_ns": t_ns, "kind": kind, "data": data}, allow_nan=False, separators=(",", ":")).encode()


def decode_event(data: bytes) -> tuple[str, dict[str, Any]]:
    """``(kind, data)`` of a JSON event."""
    try:
        obj = json.loads(data)
        return str(obj["kind"]), dict(obj["data"])
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"malformed event message: {exc}") from exc


def ros_pose_to_ours(rows: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split ROS pose rows (n, 7) ``[p, x, y, z, w]`` into position (n, 3) and ``wxyz`` (n, 4)."""
    ours = rows[:, _POSE_FROM_ROS]
    return np.ascontiguousarray(ours[:, :3]), np.ascontiguousarray(ours[:, 3:])


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """Lossless PNG of a uint8 grey image (compression level 1: speckle barely compresses further, and level 1 keeps
    a 256x256 frame near 1.5 ms on one core)."""
    import cv2

    ok, buffer = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RecordingError(f"OpenCV could not PNG-encode an image of shape {image.shape}")
    return bytes(buffer)


def decode_png(png: bytes, shape: tuple[int, int] | None) -> NDArray[np.uint8]:
    """A uint8 grey frame from PNG bytes; raises ``RecordingError`` if it is not a PNG of ``shape``."""
    import cv2

    image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint8 or image.ndim != 2:
        raise RecordingError("ultrasound frame is not a grey 8-bit PNG; the file is corrupt")
    if shape is not None and image.shape != shape:
        raise RecordingError(f"ultrasound frame has shape {image.shape}, the recording's frames are {shape}")
    return np.asarray(image, dtype=np.uint8)
