"""The KMP input choices: what the force model is conditioned on (DESIGN.md, pipeline point 6).

Every choice is computed from the scan state the control loop has each tick (time since contact start, arc length
travelled, dwell time at the current place), and in training from a prepared demonstration's own arrays:

- ``phase``: time since contact start (on the reference's time line after Soft-DTW alignment);
- ``arclength``: distance travelled along the scan;
- ``position``: displacement along the scan frame's x axis (equal to the arc length on a straight forward path,
  which is the path the robot follows, so the control loop passes its arc length);
- ``arclength_dwell``: arc length plus the time spent at that place, which keeps the spatial meaning and still
  separates the press (short dwell) from the release (long dwell) of a compression. The dwell saturates at the
  longest the reference scan stood still (``dwell_limit_s``): past it nothing was demonstrated, and standing
  longer than the demonstration did means staying at the force it ended its pause with, not extrapolating.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.learning.preprocessing import PreparedDemonstration

FloatArray = NDArray[np.float64]

INPUT_KINDS: tuple[str, ...] = ("phase", "arclength", "position", "arclength_dwell")
#: The default, chosen by ``benchmarks/input_choice.py`` (see docs/LEARNING.md for the figures).
DEFAULT_INPUT_KIND = "arclength_dwell"


def check_input_kind(kind: str) -> str:
    """``kind`` if it is one of ``INPUT_KINDS``, else a ``ValueError`` listing them."""
    if kind not in INPUT_KINDS:
        raise ValueError(f"unknown KMP input {kind!r}; choose one of {', '.join(INPUT_KINDS)}")
    return kind


def n_inputs(kind: str) -> int:
    """Number of input dimensions of ``kind``."""
    return 2 if check_input_kind(kind) == "arclength_dwell" else 1


def state_inputs(
    kind: str, time_s: ArrayLike, arclength_m: ArrayLike, dwell_s: ArrayLike, *, dwell_limit_s: float = np.inf
) -> FloatArray:
    """Raw (unnormalised) inputs shape (m, I) from scan states given as arrays shape (m,) (s, m, s).

    ``dwell_limit_s`` (s) saturates the dwell of ``arclength_dwell`` (see the module docstring).
    """
    check_input_kind(kind)
    t, s, d = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (time_s, arclength_m, dwell_s))
    if not t.shape == s.shape == d.shape or t.ndim != 1:
        raise ValueError(f"time_s, arclength_m and dwell_s need one shape (m,), got {t.shape}, {s.shape}, {d.shape}")
    if kind == "phase":
        return t[:, None]
    if kind in ("arclength", "position"):
        return s[:, None]
    return np.stack([s, np.minimum(d, dwell_limit_s)], axis=1)


def demo_inputs(
    kind: str,
    demo: PreparedDemonstration,
    time_s: ArrayLike | None = None,
    *,
    arclength_m: ArrayLike | None = None,
    dwell_limit_s: float = np.inf,
) -> FloatArray:
    """Raw inputs shape (n, I) of a prepared demonstration at its own samples.

    ``time_s`` overrides the time column (the reference's time line for an aligned demonstration), ``arclength_m``
    the arc length (registered to the reference, ``registration``); ``dwell_limit_s`` (s) saturates the dwell as
    in ``state_inputs``.
    """
    check_input_kind(kind)
    t = demo.t_s if time_s is None else np.asarray(time_s, dtype=float)
    if kind == "position":
        return demo.position[:, :1].copy()
    s = demo.arclength_m if arclength_m is None else arclength_m
    return state_inputs(kind, t, s, demo.dwell_s, dwell_limit_s=dwell_limit_s)
