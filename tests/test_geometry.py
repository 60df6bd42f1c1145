"""sonorepro.geometry against scipy's Rotation (scalar-last) as the independent oracle."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sonorepro import geometry


@pytest.fixture
def rotations() -> Rotation:
    return Rotation.random(50, random_state=3)


def test_scipy_round_trip_reorders_scalar_first(rotations: Rotation) -> None:
    q = geometry.from_scipy(rotations)
    xyzw = rotations.as_quat()
    assert np.allclose(np.abs(q[:, 0]), np.abs(xyzw[:, 3]))
    assert np.all(q[:, 0] >= 0.0)
    assert np.allclose(geometry.to_scipy(q).as_matrix(), rotations.as_matrix())


def test_multiply_composes_like_scipy(rotations: Rotation) -> None:
    a, b = rotations[:25], rotations[25:]
    product = geometry.multiply(geometry.from_scipy(a), geometry.from_scipy(b))
    assert np.allclose(geometry.to_matrix(product), (a * b).as_matrix())


def test_conjugate_inverts(rotations: Rotation) -> None:
    q = geometry.from_scipy(rotations)
    identity = geometry.multiply(q, geometry.conjugate(q))
    assert np.allclose(np.abs(identity[:, 0]), 1.0)


def test_rotate_matches_scipy(rotations: Rotation) -> None:
    v = np.random.default_rng(0).normal(size=(50, 3))
    assert np.allclose(geometry.rotate(geometry.from_scipy(rotations), v), rotations.apply(v))


def test_make_continuous_removes_sign_flips() -> None:
    q = geometry.from_scipy(Rotation.from_rotvec(np.linspace(0, 3.0, 40)[:, None] * [0, 0, 1.0]))
    flipped = q * np.where(np.arange(40) % 3 == 0, -1.0, 1.0)[:, None]
    continuous = geometry.make_continuous(flipped)
    assert np.all(np.einsum("ij,ij->i", continuous[1:], continuous[:-1]) > 0)
    assert np.allclose(geometry.to_matrix(continuous), geometry.to_matrix(q))


def test_slerp_takes_the_short_way_through_a_sign_flip() -> None:
    q0 = geometry.from_rotvec([0.0, 0.0, 0.2])
    q1 = -geometry.from_rotvec([0.0, 0.0, 0.4])  # same rotation as +q, opposite hemisphere
    mid = geometry.slerp([0.0, 1.0], [q0, q1], [0.5])
    assert np.allclose(geometry.to_rotvec(mid[0]), [0.0, 0.0, 0.3])


def test_rotvec_round_trip(rotations: Rotation) -> None:
    rotvec = rotations.as_rotvec()
    assert np.allclose(geometry.to_rotvec(geometry.from_rotvec(rotvec)), rotvec)


def test_orientation_error_is_the_rotation_between() -> None:
    actual = geometry.from_rotvec([0.1, -0.2, 0.05])
    delta = np.array([0.01, 0.02, -0.03])
    target = geometry.multiply(geometry.from_rotvec(delta), actual)
    assert np.allclose(geometry.orientation_error(target, actual), delta)
    assert np.allclose(geometry.orientation_error(target, -actual), delta)


def test_integrate_matches_orientation_error() -> None:
    q = geometry.from_rotvec([0.3, 0.0, 0.0])
    omega = np.array([0.0, 0.5, 0.0])
    q_next = geometry.integrate(q, omega, 0.01)
    assert np.allclose(geometry.orientation_error(q_next, q), omega * 0.01)


def test_bad_shapes_and_zero_quaternions_are_refused() -> None:
    with pytest.raises(ValueError, match="4 components"):
        geometry.to_scipy([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="zero quaternion"):
        geometry.normalize([0.0, 0.0, 0.0, 0.0])
