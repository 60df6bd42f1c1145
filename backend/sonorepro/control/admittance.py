"""Cartesian admittance control, paper eqs. 16-17, as a pure function: no I/O, no clock, no device.

Translation (eq. 16) in the task frame T (the desired TCP frame: x along the scan, z the probe axis)::

    M e'' + D e' + K e = h + f_d,      e = R_d^T (x_c - x_d),  K = diag(Kx, Ky, 0)  (eq. 17)

``h`` is the measured wrench force the environment exerts on the TCP (it pushes the probe back out, so along the
probe axis ``h_z = -contact force``) and ``f_d = (0, 0, target)`` the feed-forward force target. With ``Kz = 0``
the probe axis settles where ``contact force = target``; x and y are springs to the path. Orientation is the
rotational analogue on quaternions: a spring-damper driving the commanded orientation to the desired one (the
probe held normal to the surface). The paper controls no torque (gel makes friction negligible), so no measured
torque enters. Integration is semi-implicit Euler, stable for ``D dt / M < 2`` (checked by ``ControlConfig``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sonorepro import geometry
from sonorepro.control.config import ControlConfig
from sonorepro.hardware.interfaces import Pose

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AdmittanceGains:
    """Virtual dynamics per task axis: ``mass`` (3,) kg, ``damping`` (3,) N·s/m, ``stiffness`` (3,) N/m; and the
    rotational inertia (kg·m²), damping (N·m·s/rad) and stiffness (N·m/rad) that hold the orientation."""

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    rot_inertia: float
    rot_damping: float
    rot_stiffness: float

    @classmethod
    def from_config(cls, config: ControlConfig) -> AdmittanceGains:
        """The gains a ``ControlConfig`` holds."""
        return cls(
            mass=np.asarray(config.mass_kg, dtype=float),
            damping=np.asarray(config.damping_n_s_m, dtype=float),
            stiffness=np.asarray(config.stiffness_n_m, dtype=float),
            rot_inertia=config.rot_inertia,
            rot_damping=config.rot_damping,
            rot_stiffness=config.rot_stiffness,
        )


@dataclass(frozen=True, slots=True)
class AdmittanceState:
    """Controller state: ``error`` (3,) m and ``error_velocity`` (3,) m/s of the compliant frame relative to the
    desired one, in the task frame; ``orientation`` (4,) wxyz commanded; ``angular_velocity`` (3,) rad/s in base."""

    error: FloatArray
    error_velocity: FloatArray
    orientation: FloatArray
    angular_velocity: FloatArray

    @classmethod
    def at_rest(cls, orientation_wxyz: FloatArray, error: FloatArray | None = None) -> AdmittanceState:
        """A state at rest with commanded orientation ``orientation_wxyz`` and offset ``error`` (default zero)."""
        return cls(
            error=np.zeros(3) if error is None else np.asarray(error, dtype=float).copy(),
            error_velocity=np.zeros(3),
            orientation=geometry.normalize(orientation_wxyz),
            angular_velocity=np.zeros(3),
        )


@dataclass(frozen=True, slots=True)
class ControlCommand:
    """What one step produces: the next ``state``, the commanded TCP ``pose`` in base, and its ``velocity`` (3,)
    m/s in base (desired velocity plus the compliant motion), which the supervisor checks before sending."""

    state: AdmittanceState
    pose: Pose
    velocity: FloatArray


# Closed-form single-quaternion helpers for the 500 Hz hot path: ``sonorepro.geometry`` goes through scipy's
# Rotation, which costs tens of microseconds per call on one quaternion. The tests check these against it.
def _matrix(q: FloatArray) -> FloatArray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _rotvec(q: FloatArray) -> FloatArray:
    """Rotation vector (rad) of unit quaternion ``q``, the short way round."""
    if q[0] < 0.0:
        q = -q
    sin_half = float(np.linalg.norm(q[1:]))
    if sin_half < 1e-12:
        return 2.0 * q[1:]
    return (2.0 * np.arctan2(sin_half, q[0]) / sin_half) * q[1:]


def _from_rotvec(v: FloatArray) -> FloatArray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
    return np.concatenate([[np.cos(0.5 * angle)], (np.sin(0.5 * angle) / angle) * v])


def probe_axis(q_wxyz: FloatArray) -> FloatArray:
    """The probe axis (tcp z) in base (3,) of TCP orientation ``q_wxyz``."""
    return _matrix(np.asarray(q_wxyz, dtype=float))[:, 2]


def orientation_error(q_target: FloatArray, q_actual: FloatArray) -> FloatArray:
    """Rotation vector (3,) rad in base turning ``q_actual`` into ``q_target`` (as ``geometry.orientation_error``)."""
    conj = q_actual * np.array([1.0, -1.0, -1.0, -1.0])
    return _rotvec(_multiply(q_target, conj))


def integrate(q: FloatArray, angular_velocity: FloatArray, dt: float) -> FloatArray:
    """``q`` turned by base-frame ``angular_velocity`` (rad/s) for ``dt`` s (as ``geometry.integrate``)."""
    turned = _multiply(_from_rotvec(angular_velocity * dt), q)
    return turned / np.linalg.norm(turned)


def step(
    state: AdmittanceState,
    measured_force: FloatArray,
    target_force: float,
    dt: float,
    *,
    desired: Pose,
    desired_velocity: FloatArray,
    gains: AdmittanceGains,
    probe_damping_scale: float = 1.0,
) -> ControlCommand:
    """Advance the admittance dynamics by one tick.

    Parameters
    ----------
    state : AdmittanceState
        The state after the previous tick.
    measured_force : ndarray, shape (3,), N
        Force the environment exerts on the TCP, in ``base`` (ur-rtde's ``getActualTCPForce`` convention).
    target_force : float, N
        Contact force target along the probe axis (+pressing), already clamped by the safety supervisor.
    dt : float, s
        Tick length, > 0.
    desired : Pose
        Desired TCP pose ``x_d`` in base; its orientation defines the task frame (z = probe axis).
    desired_velocity : ndarray, shape (3,), m/s
        Velocity of ``x_d`` in base (the reference's translation).
    gains : AdmittanceGains
        Virtual mass, damping and stiffness.
    probe_damping_scale : float
        Factor >= 1 on the probe-axis damping: softer force tracking (variance-aware option).

    Returns
    -------
    ControlCommand
        Next state, commanded pose ``x_c = x_d + R_d e`` and its velocity.
    """
    if not dt > 0.0:
        raise ValueError(f"dt must be positive, got {dt}")
    if not probe_damping_scale >= 1.0:
        raise ValueError(f"probe_damping_scale must be >= 1, got {probe_damping_scale}")
    rotation = _matrix(np.asarray(desired.orientation, dtype=float))
    force_task = rotation.T @ np.asarray(measured_force, dtype=float)
    force_task[2] += target_force
    damping = gains.damping.copy()
    damping[2] *= probe_damping_scale
    accel = (force_task - damping * state.error_velocity - gains.stiffness * state.error) / gains.mass
    error_velocity = state.error_velocity + accel * dt
    error = state.error + error_velocity * dt

    rot_error = orientation_error(np.asarray(desired.orientation, dtype=float), state.orientation)
    ang_accel = (gains.rot_stiffness * rot_error - gains.rot_damping * state.angular_velocity) / gains.rot_inertia
    angular_velocity = state.angular_velocity + ang_accel * dt
    orientation = integrate(state.orientation, angular_velocity, dt)

    new_state = AdmittanceState(error, error_velocity, orientation, angular_velocity)
    pose = Pose(position=desired.position + rotation @ error, orientation=orientation)
    velocity = np.asarray(desired_velocity, dtype=float) + rotation @ error_velocity
    return ControlCommand(state=new_state, pose=pose, velocity=velocity)
