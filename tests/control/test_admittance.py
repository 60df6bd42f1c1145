"""The admittance controller (eqs. 16-17) against independent oracles: a continuous-time ODE solution by scipy for
the probe axis pressing on a spring, closed-form steady states, and rotation invariance of the task frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from sonorepro import geometry
from sonorepro.control import AdmittanceState, ControlConfig, step
from sonorepro.control.admittance import AdmittanceGains
from sonorepro.control.reference import normal_orientation
from sonorepro.hardware.interfaces import Pose

DOWN = normal_orientation([1.0, 0.0, 0.0])  # probe z = -base z, x along base x
DT = 0.002


def _run_on_spring(target_n: float, stiffness: float, seconds: float, gains: AdmittanceGains):
    """The commanded position drives an ideal robot pressing a spring surface at base z = 0 (probe above it)."""
    desired = Pose(np.zeros(3), DOWN)
    state = AdmittanceState.at_rest(DOWN)
    forces, depths = [], []
    for _ in range(round(seconds / DT)):
        depth = max(state.error[2], 0.0)  # task z is the probe axis, into the surface
        reaction = np.array([0.0, 0.0, stiffness * depth])  # the surface pushes the probe back up (+base z)
        command = step(state, reaction, target_n, DT, desired=desired, desired_velocity=np.zeros(3), gains=gains)
        state = command.state
        forces.append(stiffness * depth)
        depths.append(state.error[2])
    return np.array(forces), np.array(depths), state


def test_probe_axis_step_response_matches_continuous_dynamics() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    m, d = gains.mass[2], gains.damping[2]
    k_env, target = 2000.0, 6.0
    _, depths, _ = _run_on_spring(target, k_env, 1.0, gains)

    # Oracle: m z'' + d z' = target - k z, integrated by an adaptive RK solver.
    sol = solve_ivp(
        lambda t, y: [y[1], (target - k_env * y[0] - d * y[1]) / m],
        (0.0, 1.0),
        [0.0, 0.0],
        t_eval=np.arange(1, depths.size + 1) * DT,
        rtol=1e-9,
        atol=1e-12,
    )
    assert np.max(np.abs(depths - sol.y[0])) < 0.03 * target / k_env  # Euler's O(dt) error, under 3 % of the depth


def test_probe_axis_settles_on_the_target_force() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    for stiffness in (800.0, 3000.0):
        forces, _, state = _run_on_spring(9.0, stiffness, 3.0, gains)  # 12 time constants D / k
        assert forces[-1] == pytest.approx(9.0, abs=1e-3)  # K_z = 0: force, not position, is tracked
        assert abs(state.error_velocity[2]) < 1e-5


def test_lateral_axes_track_position_with_the_configured_stiffness() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    desired = Pose(np.array([0.3, -0.1, 0.05]), DOWN)
    state = AdmittanceState.at_rest(DOWN, error=np.array([0.004, -0.003, 0.0]))
    lateral = np.array([1.35, 0.0, 0.0])  # a constant friction-like push along +base x
    for _ in range(8000):  # 16 s: the slow lateral pole K / D = 0.54 1/s (the paper's gains) decays e^-8.6
        state = step(state, lateral, 0.0, DT, desired=desired, desired_velocity=np.zeros(3), gains=gains).state
    # Steady state of M e'' + D e' + K e = h: e = h / K on x; y springs back to the path.
    assert state.error[0] == pytest.approx(1.35 / 270.0, rel=1e-3)
    assert abs(state.error[1]) < 1e-6


def test_commanded_pose_is_desired_plus_rotated_error_and_velocity_adds_reference() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    desired = Pose(np.array([0.35, -0.1, 0.045]), DOWN)
    state = AdmittanceState.at_rest(DOWN, error=np.array([0.0, 0.0, 0.002]))
    v_ref = np.array([0.01, 0.0, 0.0])
    command = step(state, np.zeros(3), 5.0, DT, desired=desired, desired_velocity=v_ref, gains=gains)
    rotation = geometry.to_matrix(DOWN)
    assert np.allclose(command.pose.position, desired.position + rotation @ command.state.error)
    assert np.allclose(command.velocity, v_ref + rotation @ command.state.error_velocity)
    assert command.pose.position[2] < desired.position[2]  # task +z (into the patient) is base -z


def test_orientation_converges_to_the_surface_normal_and_stays_unit() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    tilted = geometry.multiply(geometry.from_rotvec([0.15, -0.1, 0.0]), DOWN)
    state = AdmittanceState.at_rest(tilted)
    desired = Pose(np.zeros(3), DOWN)
    errors = []
    for _ in range(1000):
        state = step(state, np.zeros(3), 0.0, DT, desired=desired, desired_velocity=np.zeros(3), gains=gains).state
        errors.append(np.linalg.norm(geometry.orientation_error(DOWN, state.orientation)))
        assert np.linalg.norm(state.orientation) == pytest.approx(1.0, abs=1e-9)
    assert errors[-1] < 1e-4
    assert max(errors) <= np.linalg.norm([0.15, -0.1]) + 1e-9  # critically damped: no overshoot past the start


def test_softening_slows_force_tracking() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    desired = Pose(np.zeros(3), DOWN)

    def velocity_after(scale: float) -> float:
        state = AdmittanceState.at_rest(DOWN)
        for _ in range(250):
            state = step(
                state,
                np.zeros(3),
                6.0,
                DT,
                desired=desired,
                desired_velocity=np.zeros(3),
                gains=gains,
                probe_damping_scale=scale,
            ).state
        return float(state.error_velocity[2])

    # Free air terminal speed is target / (scale * D_z).
    assert velocity_after(1.0) == pytest.approx(6.0 / 200.0, rel=1e-3)
    assert velocity_after(2.0) == pytest.approx(6.0 / 400.0, rel=1e-3)


@settings(max_examples=25, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    force=st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3),
    target=st.floats(0.0, 30.0),
)
def test_the_task_frame_turns_with_the_desired_orientation(rotvec, force, target) -> None:
    """Rotating the desired pose and the measured force together rotates the commanded motion the same way."""
    gains = AdmittanceGains.from_config(ControlConfig())
    turn = geometry.from_rotvec(rotvec)
    q0, q1 = DOWN, geometry.multiply(turn, DOWN)
    base = step(
        AdmittanceState.at_rest(q0),
        np.array(force),
        target,
        DT,
        desired=Pose(np.zeros(3), q0),
        desired_velocity=np.zeros(3),
        gains=gains,
    )
    turned = step(
        AdmittanceState.at_rest(q1),
        geometry.rotate(turn, force),
        target,
        DT,
        desired=Pose(np.zeros(3), q1),
        desired_velocity=np.zeros(3),
        gains=gains,
    )
    assert np.allclose(turned.state.error, base.state.error, atol=1e-12)
    assert np.allclose(turned.pose.position, geometry.rotate(turn, base.pose.position), atol=1e-12)


def test_bad_arguments_raise() -> None:
    gains = AdmittanceGains.from_config(ControlConfig())
    state, desired = AdmittanceState.at_rest(DOWN), Pose(np.zeros(3), DOWN)
    with pytest.raises(ValueError, match="dt must be positive"):
        step(state, np.zeros(3), 1.0, 0.0, desired=desired, desired_velocity=np.zeros(3), gains=gains)
    with pytest.raises(ValueError, match="probe_damping_scale"):
        step(
            state,
            np.zeros(3),
            1.0,
            DT,
            desired=desired,
            desired_velocity=np.zeros(3),
            gains=gains,
            probe_damping_scale=0.5,
        )


@settings(max_examples=50, deadline=None)
@given(
    a=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    b=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    w=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
)
def test_fast_quaternion_helpers_agree_with_geometry(a, b, w) -> None:
    """The hot-path helpers against the scipy-backed ``sonorepro.geometry`` (the oracle)."""
    from sonorepro.control import admittance

    qa, qb = geometry.from_rotvec(a), geometry.from_rotvec(b)
    assert np.allclose(admittance._matrix(qa), geometry.to_matrix(qa), atol=1e-12)
    assert np.allclose(admittance.orientation_error(qa, qb), geometry.orientation_error(qa, qb), atol=1e-9)
    assert np.allclose(
        np.abs(admittance.integrate(qa, np.array(w), DT) @ geometry.integrate(qa, w, DT)), 1.0, atol=1e-12
    )
