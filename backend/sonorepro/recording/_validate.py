"""Input checks for the writer: each raises ``ValueError`` (or ``TypeError`` for a wrong type) saying what to fix."""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

# The header stamp is int32 seconds; any monotonic clock (time since boot, simulated time) fits far inside it.
MAX_T_NS = (2**31 - 1) * 1_000_000_000
UNIT_NORM_TOLERANCE = 1e-3


def time_ns(t_ns: object, stream: str) -> int:
    """``t_ns`` as a Python int, checked to be an integer nanosecond time stamp in [0, MAX_T_NS]."""
    if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
        raise TypeError(
            f"{stream}: t_ns must be an int of nanoseconds (time.monotonic_ns() or the simulated clock), "
            f"got {type(t_ns).__name__} {t_ns!r}"
        )
    value = int(t_ns)
    if not 0 <= value <= MAX_T_NS:
        raise ValueError(f"{stream}: t_ns={value} is outside [0, {MAX_T_NS}] ns")
    return value


def floats(value: ArrayLike, size: int, name: str, *, finite: bool = True) -> tuple[float, ...]:
    """``value`` as ``size`` Python floats; non-finite entries are refused unless ``finite`` is False.

    Called several times per 1 kHz sample, so a float ndarray of the right shape takes a fast path.
    """
    if isinstance(value, np.ndarray) and value.shape == (size,) and value.dtype.kind == "f":
        items: tuple[float, ...] = tuple(value.tolist())
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{name} must be {size} numbers, got {value!r}") from exc
        if arr.shape != (size,):
            raise ValueError(f"expected {name} of shape ({size},), got {arr.shape}")
        items = tuple(arr.tolist())
    if finite and not all(map(math.isfinite, items)):
        raise ValueError(f"{name} contains NaN or infinity ({list(items)}); drop the sample or fix its source")
    return items


def unit_quaternion(value: ArrayLike, name: str, *, finite: bool = True) -> tuple[float, ...]:
    """A ``wxyz`` quaternion (4 floats) of unit norm (within 1e-3) when ``finite``."""
    q = floats(value, 4, f"{name} (wxyz)", finite=finite)
    norm = math.sqrt(math.fsum(c * c for c in q))
    if finite and abs(norm - 1.0) > UNIT_NORM_TOLERANCE:
        raise ValueError(
            f"{name} {list(q)} has norm {norm:.6f}; pass a unit quaternion wxyz (sonorepro.geometry.normalize)"
        )
    return q


def finite_float(value: object, name: str) -> float:
    """``value`` as a finite float."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a number, got a bool")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(number):
        raise ValueError(f"{name} is {number}; it must be finite")
    return number


def label(value: object, name: str) -> str:
    """A non-empty string label; an ``Enum`` member with a string value (e.g. ``RobotMode``) gives its value."""
    if isinstance(value, Enum):
        value = value.value
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name} must be a non-empty string, got {value!r}")
    if "\x00" in value:
        raise ValueError(f"{name} {value!r} contains a NUL character, which ROS strings cannot hold")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise ValueError(f"{name} {value!r} is not valid Unicode text ({exc.reason})") from exc
    return value


def grey_image(image: object) -> NDArray[np.uint8]:
    """A 2-D uint8 array (C-contiguous copy only when needed)."""
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8 grey (0..255), got dtype {image.dtype}; scale and cast it first")
    if image.ndim != 2 or 0 in image.shape:
        raise ValueError(f"image must have shape (rows, cols) with rows, cols > 0, got {image.shape}")
    return np.ascontiguousarray(image)


def spacing(mm_per_pixel: object) -> tuple[float, float]:
    """``(row_mm, col_mm)``, both finite and positive."""
    row_mm, col_mm = floats(mm_per_pixel, 2, "mm_per_pixel")  # type: ignore[arg-type]
    if row_mm <= 0 or col_mm <= 0:
        raise ValueError(f"mm_per_pixel must be positive (row spacing, column spacing) in mm, got {[row_mm, col_mm]}")
    return row_mm, col_mm


def _json_default(obj: object) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    raise TypeError(f"event data value {obj!r} of type {type(obj).__name__} is not JSON-serialisable")


def event_data(data: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """A JSON-safe copy of ``data`` (numpy values become lists and numbers) and its JSON text."""
    import json

    if not isinstance(data, Mapping):
        raise TypeError(f"event data must be a mapping, got {type(data).__name__}")
    if not all(isinstance(k, str) for k in data):
        raise ValueError(f"event data keys must be strings, got {list(data)}")
    try:
        text = json.dumps(dict(data), default=_json_default, allow_nan=False)
    except ValueError as exc:
        raise ValueError(f"event data must not contain NaN or infinity: {exc}") from exc
    copy: dict[str, Any] = json.loads(text)
    return copy, text
