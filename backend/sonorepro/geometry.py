"""Rotations and poses in sonorepro's conventions (docs/CONVENTIONS.md): quaternions are scalar-first ``wxyz``.

scipy's ``Rotation`` is scalar-last; this module is the only place that converts, so no caller reorders
quaternion components by hand. Every function accepts a single quaternion shape (4,) or a stack shape (n, 4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

FloatArray = NDArray[np.float64]

IDENTITY_WXYZ: FloatArray = np.array([1.0, 0.0, 0.0, 0.0])


def _as_quat(q: ArrayLike) -> FloatArray:
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1] != 4:
        raise ValueError(f"expected quaternions with 4 components (wxyz) in the last axis, got shape {arr.shape}")
    return arr


def to_scipy(q_wxyz: ArrayLike) -> Rotation:
    """A scipy ``Rotation`` from quaternion(s) ``wxyz``, shape (4,) or (n, 4)."""
    return Rotation.from_quat(np.roll(_as_quat(q_wxyz), -1, axis=-1))


def from_scipy(rotation: Rotation) -> FloatArray:
    """Quaternion(s) ``wxyz`` of a scipy ``Rotation``, with a non-negative scalar part."""
    q = np.roll(rotation.as_quat(), 1, axis=-1)
    return np.where(q[..., :1] < 0.0, -q, q)


def normalize(q_wxyz: ArrayLike) -> FloatArray:
    """Unit quaternion(s); raises ``ValueError`` for a zero quaternion."""
    q = _as_quat(q_wxyz)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("cannot normalise a zero quaternion (was a missing tracking frame passed as zeros?)")
    return q / norm


def multiply(a_wxyz: ArrayLike, b_wxyz: ArrayLike) -> FloatArray:
    """Hamilton product ``a * b`` (rotation ``b`` applied first, then ``a``)."""
    a, b = _as_quat(a_wxyz), _as_quat(b_wxyz)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q_wxyz: ArrayLike) -> FloatArray:
    """The inverse rotation of unit quaternion(s)."""
    q = _as_quat(q_wxyz).copy()
    q[..., 1:] *= -1.0
    return q


def rotate(q_wxyz: ArrayLike, vectors: ArrayLike) -> FloatArray:
    """Rotate ``vectors`` shape (3,) or (n, 3) by quaternion(s) ``q_wxyz``."""
    return np.asarray(to_scipy(q_wxyz).apply(np.asarray(vectors, dtype=float)), dtype=float)


def make_continuous(q_wxyz: ArrayLike) -> FloatArray:
    """Flip signs along a sequence shape (n, 4) so consecutive quaternions lie in the same hemisphere.

    ``q`` and ``-q`` are the same rotation; interpolating or differencing across a sign flip goes the long way round.
    """
    q = _as_quat(q_wxyz).copy()
    if q.ndim != 2:
        raise ValueError(f"expected a sequence of quaternions of shape (n, 4), got {q.shape}")
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))])
    return q * flips[:, None]


def slerp(times: ArrayLike, q_wxyz: ArrayLike, new_times: ArrayLike) -> FloatArray:
    """Spherical linear interpolation of a quaternion sequence shape (n, 4) at ``new_times`` (same unit as
    ``times``, strictly increasing, inside ``[times[0], times[-1]]``). Returns shape (m, 4), sign-continuous."""
    t = np.asarray(times, dtype=float)
    q = normalize(q_wxyz)
    if t.ndim != 1 or q.shape != (t.size, 4):
        raise ValueError(f"expected times (n,) and quaternions (n, 4), got {t.shape} and {q.shape}")
    interpolated = Slerp(t, to_scipy(q))(np.asarray(new_times, dtype=float))
    return make_continuous(np.roll(interpolated.as_quat(), 1, axis=-1))


def to_rotvec(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation vector(s) (axis times angle, rad) as ur-rtde expects, shape (3,) or (n, 3)."""
    return np.asarray(to_scipy(q_wxyz).as_rotvec(), dtype=float)


def from_rotvec(rotvec: ArrayLike) -> FloatArray:
    """Quaternion(s) ``wxyz`` from rotation vector(s) (rad)."""
    return from_scipy(Rotation.from_rotvec(np.asarray(rotvec, dtype=float)))


def to_matrix(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) or stack (n, 3, 3)."""
    return np.asarray(to_scipy(q_wxyz).as_matrix(), dtype=float)


def from_matrix(matrix: ArrayLike) -> FloatArray:
    """Quaternion(s) ``wxyz`` from rotation matrix (3, 3) or stack (n, 3, 3)."""
    return from_scipy(Rotation.from_matrix(np.asarray(matrix, dtype=float)))


def orientation_error(q_target_wxyz: ArrayLike, q_actual_wxyz: ArrayLike) -> FloatArray:
    """The rotation vector (rad, in the base frame) that turns ``q_actual`` into ``q_target``: the shortest way,
    so the error is continuous through the ``q``/``-q`` ambiguity. Shape (3,) or (n, 3)."""
    delta = multiply(_as_quat(q_target_wxyz), conjugate(q_actual_wxyz))
    delta = np.where(delta[..., :1] < 0.0, -delta, delta)
    return to_rotvec(delta)


def integrate(q_wxyz: ArrayLike, angular_velocity: ArrayLike, dt_s: float) -> FloatArray:
    """Rotate ``q`` by a base-frame angular velocity (rad/s) held for ``dt_s`` seconds."""
    step = from_rotvec(np.asarray(angular_velocity, dtype=float) * dt_s)
    return normalize(multiply(step, q_wxyz))
