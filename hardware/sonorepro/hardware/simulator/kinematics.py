"""UR5e kinematics for the simulated robot, through ``ur-analytic-ik`` (closed-form, about 20 us per solve).

Poses are of the probe tip (``tcp``) in the UR ``base`` frame, the frame ``ur_analytic_ik`` uses (at q = 0 the
flange sits at x = -0.817 m, as the UR controller reports). The probe is mounted on the flange with its tip
``tcp_offset_m`` along the flange z axis, so the tcp z axis is the probe axis, pointing into the patient.
"""

from __future__ import annotations

import math

import numpy as np
import ur_analytic_ik
from numpy.typing import ArrayLike, NDArray

from sonorepro.geometry import from_matrix
from sonorepro.hardware.interfaces import Pose

FloatArray = NDArray[np.float64]

DEFAULT_TCP_OFFSET_M = 0.16
"""Flange to probe tip along the flange z axis (m): a probe holder plus a linear probe."""


class UnreachablePoseError(ValueError):
    """No joint configuration puts the tcp at the requested pose; move the target inside the UR5e's reach."""


def quaternion_matrix(q_wxyz: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of one unit quaternion ``wxyz``.

    The closed form, because the simulator needs it every 1 ms substep and ``sonorepro.geometry.to_matrix`` (scipy)
    costs ten times more for a single rotation; ``tests/hardware/simulator/test_robot.py`` checks they agree.
    """
    return np.array(_rotation_rows(q_wxyz))


def _rotation_rows(q_wxyz: ArrayLike) -> list[list[float]]:
    w, x, y, z = np.asarray(q_wxyz, dtype=float).tolist()
    return [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]


def pose_to_matrix(pose: Pose) -> FloatArray:
    """Homogeneous transform (4, 4) of ``pose`` (position m, orientation wxyz)."""
    # Built from one nested list: the simulated robot solves IK twice per 2 ms tick, and np.eye plus slice
    # assignments cost more than the solve's own set-up.
    r0, r1, r2 = _rotation_rows(pose.orientation)
    px, py, pz = np.asarray(pose.position, dtype=float).tolist()
    return np.array([[*r0, px], [*r1, py], [*r2, pz], [0.0, 0.0, 0.0, 1.0]])


def matrix_to_pose(T: ArrayLike) -> Pose:
    """The ``Pose`` of a homogeneous transform (4, 4)."""
    T = np.asarray(T, dtype=float)
    return Pose(position=T[:3, 3].copy(), orientation=from_matrix(T[:3, :3]))


class Ur5eKinematics:
    """Forward and inverse kinematics of a UR5e carrying a probe.

    Parameters
    ----------
    tcp_offset_m : float
        Distance (m) from the flange to the probe tip along the flange z axis.
    """

    def __init__(self, tcp_offset_m: float = DEFAULT_TCP_OFFSET_M) -> None:
        if not 0.0 <= tcp_offset_m < 0.5:
            raise ValueError(f"tcp_offset_m must be in [0, 0.5) m, got {tcp_offset_m!r}")
        self.tcp_offset_m = tcp_offset_m
        self._T_flange_tcp = np.eye(4)
        self._T_flange_tcp[2, 3] = tcp_offset_m

    def forward(self, q: ArrayLike) -> Pose:
        """The tcp pose in ``base`` for joint angles ``q`` shape (6,), radians."""
        q = _check_q(q)
        T = ur_analytic_ik.ur5e.forward_kinematics_with_tcp(*q, self._T_flange_tcp)
        return matrix_to_pose(T)

    def inverse_all(self, pose: Pose) -> list[FloatArray]:
        """Every joint solution (each shape (6,), radians) that puts the tcp at ``pose``; empty when unreachable."""
        solutions = ur_analytic_ik.ur5e.inverse_kinematics_with_tcp(pose_to_matrix(pose), self._T_flange_tcp)
        return [np.asarray(s, dtype=float) for s in solutions if np.all(np.isfinite(s))]

    def inverse_closest(self, pose: Pose, q_near: ArrayLike) -> FloatArray:
        """The joint solution shape (6,) closest to ``q_near``, so the arm does not jump between IK branches.

        Raises
        ------
        UnreachablePoseError
            When no solution exists.
        """
        q_near = _check_q(q_near)
        solutions = ur_analytic_ik.ur5e.inverse_kinematics_closest_with_tcp(
            pose_to_matrix(pose), self._T_flange_tcp, *q_near
        )
        if not solutions:
            raise UnreachablePoseError(
                f"the UR5e cannot reach tcp position {np.round(pose.position, 4).tolist()} m with orientation "
                f"{np.round(pose.orientation, 4).tolist()} (wxyz); keep targets within about 0.85 m of the base"
            )
        # The library already picks the closest branch; wrap each joint to the turn nearest q_near so that
        # successive solutions differ by small angles (joints 4-6 have +-2 pi range on a UR5e).
        return q_near + (solutions[0] - q_near + np.pi) % (2.0 * np.pi) - np.pi


def _check_q(q: ArrayLike) -> FloatArray:
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not math.isfinite(float(q.sum())):
        raise ValueError(f"expected 6 finite joint angles in radians, got shape {q.shape}")
    return q
