"""Shape checks shared by the estimators, so every error reads the same way."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def as_2d(name: str, values: ArrayLike, *, columns: int | None = None, min_rows: int = 1) -> FloatArray:
    """``values`` as a finite float array of shape (n, d); a 1-D array is read as one column.

    Raises ``ValueError`` naming ``name`` and the expected shape when the array does not fit.
    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"expected {name} of shape (n, d), got shape {arr.shape}")
    if columns is not None and arr.shape[1] != columns:
        raise ValueError(f"expected {name} of shape ({arr.shape[0]}, {columns}), got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ValueError(f"expected at least {min_rows} rows in {name}, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values; remove or interpolate them first")
    return arr


def check_positive(name: str, value: float) -> float:
    """``value`` as a float, raising ``ValueError`` unless it is finite and > 0."""
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v
