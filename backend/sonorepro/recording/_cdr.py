"""A minimal little-endian OMG CDR (XCDR1) encoder and decoder, the wire format of ROS 2 messages.

Only the primitives our message layouts use are implemented. Alignment is relative to the first byte after the
4-byte encapsulation header, as in ROS 2 (rmw_fastrtps/cyclonedds) and Foxglove's reader.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sonorepro.recording.errors import RecordingError

ENCAPSULATION = b"\x00\x01\x00\x00"
"""The 4-byte encapsulation header of little-endian CDR (XCDR1), first in every message."""
_HEADER_SIZE = len(ENCAPSULATION)

_INT32 = struct.Struct("<i")
_UINT32 = struct.Struct("<I")


@functools.lru_cache(maxsize=256)
def layout(fields: tuple[tuple[str, int], ...]) -> struct.Struct:
    """One ``struct.Struct`` for a whole CDR message, alignment padding included, so encoding is a single call.

    ``fields`` lists ``(kind, count)``: ``("i32", 1)``, ``("u32", 1)``, ``("bool", 1)``, ``("f64", n)`` (n float64
    fields in a row, or a ``float64[n]`` array: CDR gives a fixed array no length prefix), ``("str", n)`` (a string
    whose UTF-8 bytes plus the terminating NUL are n long: packed from two values, ``n`` and the bytes) and
    ``("bytes", n)`` (a ``uint8[]`` of n elements: packed from ``n`` and the bytes). The first value packed is
    always the encapsulation header (``ENCAPSULATION``).
    """
    parts = ["<4s"]
    offset = 0  # relative to the first byte after the encapsulation header

    def align(size: int) -> None:
        nonlocal offset
        pad = -offset % size
        if pad:
            parts.append(f"{pad}x")
            offset += pad

    for kind, count in fields:
        if kind in ("i32", "u32"):
            align(4)
            parts.append("i" if kind == "i32" else "I")
            offset += 4
        elif kind == "bool":
            parts.append("?")
            offset += 1
        elif kind == "f64":
            align(8)
            parts.append(f"{count}d")
            offset += 8 * count
        elif kind in ("str", "bytes"):
            align(4)
            parts.append(f"I{count}s")
            offset += 4 + count
        else:
            raise ValueError(f"unknown CDR field kind {kind!r}")
    return struct.Struct("".join(parts))


class CdrReader:
    """Reads CDR primitives from one encoded message; raises ``RecordingError`` on a malformed message."""

    __slots__ = ("_data", "_pos")

    def __init__(self, data: bytes | memoryview) -> None:
        if bytes(data[:_HEADER_SIZE]) != ENCAPSULATION:
            raise RecordingError(
                f"message is not little-endian CDR (encapsulation header {bytes(data[:_HEADER_SIZE])!r}); "
                "the file was not written by sonorepro.recording"
            )
        self._data = data
        self._pos = _HEADER_SIZE

    def _align(self, size: int) -> None:
        self._pos += -(self._pos - _HEADER_SIZE) % size

    def _take(self, size: int) -> int:
        start = self._pos
        end = start + size
        if end > len(self._data):
            raise RecordingError(f"CDR message truncated: needs {end} bytes, has {len(self._data)}")
        self._pos = end
        return start

    def offset_aligned(self, size: int) -> int:
        """Skip padding to the next ``size`` boundary and return the offset (bytes from the message start)."""
        self._align(size)
        return self._pos

    def int32(self) -> int:
        self._align(4)
        value: int = _INT32.unpack_from(self._data, self._take(4))[0]
        return value

    def uint32(self) -> int:
        self._align(4)
        value: int = _UINT32.unpack_from(self._data, self._take(4))[0]
        return value

    def string(self) -> str:
        length = self.uint32()
        if length == 0:
            raise RecordingError("CDR string without its terminating NUL")
        start = self._take(length)
        return bytes(self._data[start : start + length - 1]).decode("utf-8")

    def uint8_sequence(self) -> bytes:
        length = self.uint32()
        start = self._take(length)
        return bytes(self._data[start : start + length])


def float_rows(messages: Sequence[bytes], offset: int, count: int) -> NDArray[np.float64]:
    """The ``count`` float64 values at ``offset`` of every message, shape (len(messages), count), in one pass.

    Raises ``RecordingError`` when a message is too short to hold them.
    """
    width = 8 * count
    block = b"".join([m[offset : offset + width] for m in messages])
    if len(block) != width * len(messages):
        raise RecordingError(f"a message is shorter than {offset + width} bytes; the file is corrupt")
    return np.frombuffer(block, dtype="<f8").reshape(len(messages), count).astype(np.float64)


def string_at(message: bytes, offset: int) -> str:
    """The CDR string whose uint32 length sits at ``offset`` (already aligned) of ``message``."""
    (length,) = _UINT32.unpack_from(message, offset)
    start = offset + 4
    if length == 0 or start + length > len(message):
        raise RecordingError("CDR string overruns its message; the file is corrupt")
    return message[start : start + length - 1].decode("utf-8")
