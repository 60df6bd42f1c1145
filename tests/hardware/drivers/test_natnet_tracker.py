"""NatNet tracker: frames built as NatNet bytes and parsed by the natnet package itself, then translated."""

from __future__ import annotations

import inspect

import natnet
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sonorepro import geometry
from sonorepro.hardware.drivers.natnet_tracker import NatNetTracker
from sonorepro.hardware.drivers.testing import FakeNatNetClient, RigidBodyFrame, natnet_frame_packet, parse_natnet_frame
from sonorepro.hardware.interfaces import DeviceError, DeviceNotConnectedError

BODY = 7
XYZW = tuple(Rotation.from_euler("xyz", [10.0, -20.0, 35.0], degrees=True).as_quat())  # Motive's order


def frame(number: int, *bodies: RigidBodyFrame, timestamp_s: float | None = None) -> object:
    return parse_natnet_frame(natnet_frame_packet(number, bodies, number / 120 if timestamp_s is None else timestamp_s))


def body(valid: bool = True, position: tuple[float, float, float] = (0.1, 0.2, 0.3), rotation=XYZW) -> RigidBodyFrame:
    return RigidBodyFrame(BODY, position, rotation, valid)


def make_tracker(**kwargs: object) -> NatNetTracker:
    return NatNetTracker("192.0.2.20", "192.0.2.21", BODY, **kwargs)  # type: ignore[arg-type]


def test_valid_frame_becomes_a_wxyz_pose_of_the_same_rotation() -> None:
    sample = make_tracker().translate(frame(1, RigidBodyFrame(3, (9.0, 9.0, 9.0), (0, 0, 0, 1), True), body()))
    assert sample is not None
    assert sample.valid
    np.testing.assert_allclose(sample.pose.position, [0.1, 0.2, 0.3], atol=1e-7)  # float32 on the wire
    vectors = np.eye(3)
    np.testing.assert_allclose(
        geometry.rotate(sample.pose.orientation, vectors), Rotation.from_quat(XYZW).apply(vectors), atol=1e-6
    )
    assert sample.pose.orientation[0] == pytest.approx(XYZW[3], abs=1e-7)  # scalar first


def test_lost_body_is_kept_as_invalid_with_the_last_valid_pose() -> None:
    tracker = make_tracker()
    first = tracker.translate(frame(1, body()))
    lost = tracker.translate(frame(2, body(valid=False, position=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0, 0.0))))
    missing = tracker.translate(frame(3))
    assert first is not None
    assert lost is not None
    assert missing is not None
    assert not lost.valid
    assert not missing.valid
    np.testing.assert_array_equal(lost.pose.position, first.pose.position)
    np.testing.assert_array_equal(missing.pose.orientation, first.pose.orientation)


def test_invalid_before_any_valid_frame_carries_what_motive_sent() -> None:
    tracker = make_tracker()
    assert tracker.translate(frame(1)) is None  # never seen: no sample at all, certainly no invented pose
    sample = tracker.translate(frame(2, body(valid=False)))
    assert sample is not None
    assert not sample.valid
    np.testing.assert_allclose(sample.pose.position, [0.1, 0.2, 0.3], atol=1e-7)


def test_non_unit_quaternion_is_not_a_measurement() -> None:
    sample = make_tracker().translate(frame(1, body(rotation=(0.0, 0.0, 0.0, 0.0))))
    assert sample is not None
    assert not sample.valid


def test_millimetre_positions_are_scaled_to_metres() -> None:
    sample = make_tracker(position_scale=1e-3).translate(frame(1, body(position=(100.0, 200.0, 300.0))))
    assert sample is not None
    np.testing.assert_allclose(sample.pose.position, [0.1, 0.2, 0.3])


def test_stamps_follow_motive_time_not_network_jitter() -> None:
    arrivals = iter([10_000_000, 26_333_333, 34_000_000, 52_000_000])  # Motive time + 10 ms + jitter (ns)
    tracker = make_tracker(clock_ns=lambda: next(arrivals))
    motive_s = [0.0, 1 / 120, 2 / 120, 3 / 120]
    stamps = [tracker.translate(frame(k + 1, body(), timestamp_s=t)).t_ns for k, t in enumerate(motive_s)]  # type: ignore[union-attr]
    np.testing.assert_allclose(np.diff(stamps), np.diff(motive_s) * 1e9, atol=1.0)


def test_streaming_through_the_client_counts_lost_network_frames() -> None:
    clients: list[FakeNatNetClient] = []

    def factory(**kwargs: object) -> FakeNatNetClient:
        clients.append(FakeNatNetClient(**kwargs))  # type: ignore[arg-type]
        return clients[-1]

    tracker = make_tracker(client_factory=factory)
    tracker.connect()
    tracker.connect()  # twice: one client
    assert len(clients) == 1
    assert tracker.connected
    for number in (1, 2, 5, 6):  # frames 3 and 4 lost on the network
        clients[0].emit(frame(number, body()))
    samples = tracker.drain()
    assert len(samples) == 4
    assert all(s.valid for s in samples)
    assert tracker.dropped == 2
    assert tracker.latest() == samples[-1]
    assert tracker.drain() == []
    tracker.disconnect()
    tracker.disconnect()
    assert not clients[0].connected
    assert clients[0].on_data_frame_received_event.handlers == []
    with pytest.raises(DeviceNotConnectedError):
        tracker.drain()


def test_a_frame_that_cannot_be_translated_is_surfaced() -> None:
    clients: list[FakeNatNetClient] = []

    def factory(**kwargs: object) -> FakeNatNetClient:
        clients.append(FakeNatNetClient())
        return clients[-1]

    tracker = make_tracker(client_factory=factory)
    with tracker:
        clients[0].emit(object())  # not a NatNet frame
        assert not tracker.connected
        with pytest.raises(DeviceError, match="could not translate"):
            tracker.drain()


def test_unreachable_motive_says_what_to_check() -> None:
    tracker = make_tracker(client_factory=lambda **kw: FakeNatNetClient(reachable=False))
    with pytest.raises(DeviceError, match="Motive streams over NatNet"):
        tracker.connect()
    assert not tracker.connected


def test_fake_client_has_the_real_clients_surface() -> None:
    real = inspect.signature(natnet.NatNetClient.__init__).parameters
    fake = inspect.signature(FakeNatNetClient.__init__).parameters
    positional = [name for name, p in fake.items() if p.kind is not inspect.Parameter.KEYWORD_ONLY]
    assert positional == list(real)
    assert all(fake[name].default == real[name].default for name in real if name != "self")
    for method in ("connect", "run_async", "shutdown"):
        assert list(inspect.signature(getattr(FakeNatNetClient, method)).parameters) == list(
            inspect.signature(getattr(natnet.NatNetClient, method)).parameters
        )
    assert isinstance(inspect.getattr_static(natnet.NatNetClient, "on_data_frame_received_event"), property)
