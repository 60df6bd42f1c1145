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
    return np.array(_rotation_entries(q_wxyz)).reshape((3, 3))


def _rotation_entries(q_wxyz: ArrayLike) -> list[float]:
    """The rotation matrix of a unit quaternion ``wxyz`` as 9 floats, row by row."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float).tolist()
    return [
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    ]  # fmt: skip


def pose_to_matrix(pose: Pose) -> FloatArray:
    """Homogeneous transform (4, 4) of ``pose`` (position m, orientation wxyz)."""
    # One flat list reshaped: the simulated robot solves IK twice per 2 ms tick, and np.eye plus slice assignments
    # (or a nested list) cost more than the solve's own set-up.
    r = _rotation_entries(pose.orientation)
    px, py, pz = np.asarray(pose.position, dtype=float).tolist()
    return np.array([*r[0:3], px, *r[3:6], py, *r[6:9], pz, 0.0, 0.0, 0.0, 1.0]).reshape((4, 4))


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
        T = ur_analytic_ik.ur5e.forward_kinematics_with_tcp(*_check_q(q), self._T_flange_tcp)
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
        # Joint angles go to the library as Python floats: nanobind converts numpy scalars about ten times slower,
        # which made that conversion half the cost of a solve.
        near = _check_q(q_near)
        solutions = ur_analytic_ik.ur5e.inverse_kinematics_closest_with_tcp(
            pose_to_matrix(pose), self._T_flange_tcp, *near
        )
        if not solutions:
            raise _unreachable(pose)
        # The library already picks the closest branch; wrap each joint to the turn nearest q_near so that
        # successive solutions differ by small angles (joints 4-6 have +-2 pi range on a UR5e).
        solution, turn = solutions[0].tolist(), 2.0 * math.pi
        return np.array([n + (s - n + math.pi) % turn - math.pi for n, s in zip(near, solution, strict=True)])

    def check_reachable(self, pose: Pose) -> None:
        """Raise ``UnreachablePoseError`` when no joint configuration puts the tcp at ``pose``.

        What ``inverse_closest`` decides, without choosing a branch: for checking targets every servo tick.
        """
        if not ur_analytic_ik.ur5e.inverse_kinematics_closest_with_tcp(
            pose_to_matrix(pose), self._T_flange_tcp, *_REACH_PROBE_Q
        ):
            raise _unreachable(pose)


# Any joint angles will do for a reachability check: the library returns a solution whenever one exists.
_REACH_PROBE_Q = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _unreachable(pose: Pose) -> UnreachablePoseError:
    return UnreachablePoseError(
        f"the UR5e cannot reach tcp position {np.round(pose.position, 4).tolist()} m with orientation "
        f"{np.round(pose.orientation, 4).tolist()} (wxyz); keep targets within about 0.85 m of the base"
    )


def _check_q(q: ArrayLike) -> list[float]:
    """Six finite joint angles (rad) as Python floats, the form the library takes fastest."""
    angles = np.asarray(q, dtype=float)
    values: list[float] = angles.tolist()
    if angles.shape != (6,) or not math.isfinite(sum(values)):
        raise ValueError(f"expected 6 finite joint angles in radians, got shape {angles.shape}")
    return values
