"""OptiTrack Motive over NatNet (the ``natnet`` package) as a ``PoseTracker`` following one rigid body.

Conversions at this boundary (docs/CONVENTIONS.md): Motive sends quaternions as ``(qx, qy, qz, qw)``; sonorepro
uses ``wxyz``. Positions stay in Motive's world frame (``tracker``), scaled to metres by ``position_scale``
(1.0 for Motive's default metre units).

Tracking validity: every frame that arrives yields a sample, also when Motive lost the body, with ``valid=False``
(and the pose the sample carries is the last valid one when there was one, else what Motive sent, which must not
be used as a measurement). A frame with ``tracking_valid`` True but a non-unit quaternion is also marked invalid.
A frame that does not mention the body at all yields an invalid sample once a pose was seen. Frames lost on the
network (gaps in Motive's frame numbers) are counted in ``dropped``.

Time stamps: Motive's own frame time stamp (``suffix.timestamp``, seconds since Motive started) mapped onto the
monotonic clock (``DeviceClockMapper``), so network jitter does not distort the sample spacing.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sonorepro import geometry
from sonorepro.hardware.drivers._streams import DeviceClockMapper, StreamingDevice
from sonorepro.hardware.interfaces import DeviceError, Pose, PoseSample

NatNetClientFactory = Callable[..., Any]
"""Builds a NatNet client with ``natnet.NatNetClient``'s keyword arguments."""

_UNIT_TOLERANCE = 1e-3


class NatNetTracker(StreamingDevice[PoseSample]):
    """One Motive rigid body as a ``PoseTracker``.

    Parameters
    ----------
    server_ip : str
        The Motive PC's address.
    local_ip : str
        This computer's address on the tracking network (the interface NatNet data arrives on).
    rigid_body_id : int
        The Streaming ID of the probe's rigid body in Motive.
    use_multicast : bool
        Motive's "Transmission Type": multicast (Motive's default) or unicast.
    multicast_address : str
        The multicast group Motive streams to.
    command_port, data_port : int
        Motive's NatNet ports (1510 and 1511 by default).
    connect_timeout_s : float
        How long ``connect()`` waits for Motive's server info.
    position_scale : float
        Factor from Motive's length unit to metres.
    buffer_size : int
        Samples held between two ``drain()`` calls.
    client_factory : callable
        Builds the client (default ``natnet.NatNetClient``, imported on connect).
    clock_ns : callable
        The monotonic clock.
    """

    def __init__(
        self,
        server_ip: str,
        local_ip: str,
        rigid_body_id: int,
        *,
        use_multicast: bool = True,
        multicast_address: str = "239.255.42.99",
        command_port: int = 1510,
        data_port: int = 1511,
        connect_timeout_s: float = 5.0,
        position_scale: float = 1.0,
        buffer_size: int = 4096,
        client_factory: NatNetClientFactory | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if connect_timeout_s <= 0:
            raise ValueError(f"connect_timeout_s must be positive, got {connect_timeout_s}")
        if position_scale <= 0:
            raise ValueError(f"position_scale must be positive, got {position_scale}")
        super().__init__(
            f"NatNet rigid body {rigid_body_id} from {server_ip}", buffer_size=buffer_size, clock_ns=clock_ns
        )
        self._client_kwargs = {
            "server_ip_address": server_ip,
            "local_ip_address": local_ip,
            "multicast_address": multicast_address,
            "command_port": command_port,
            "data_port": data_port,
            "use_multicast": use_multicast,
        }
        self.rigid_body_id = rigid_body_id
        self._timeout = connect_timeout_s
        self._scale = position_scale
        self._client_factory = client_factory
        self._client: Any = None
        self._device_clock = DeviceClockMapper(clock_ns)
        self._last_valid: Pose | None = None
        self._last_frame_number: int | None = None

    def _open(self) -> None:
        import natnet  # vendor SDK only when the tracker is used

        factory = self._client_factory or natnet.NatNetClient
        client = factory(**self._client_kwargs)
        self._last_valid = None
        self._last_frame_number = None
        self._device_clock.reset()
        client.on_data_frame_received_event.handlers.append(self._on_frame)
        try:
            client.connect(timeout=self._timeout)
        except (TimeoutError, OSError, natnet.NatNetError) as exc:
            client.on_data_frame_received_event.handlers.remove(self._on_frame)
            raise DeviceError(
                f"no answer from Motive at {self._client_kwargs['server_ip_address']} within {self._timeout} s "
                f"({type(exc).__name__}: {exc}); check that Motive streams over NatNet (Edit > Settings > "
                "Streaming), the server and local IP in the device config, and the transmission type (multicast)"
            ) from exc
        client.run_async()
        self._client = client

    def _close(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            try:
                client.shutdown()
            finally:
                client.on_data_frame_received_event.handlers.remove(self._on_frame)

    def _on_frame(self, data_frame: Any) -> None:
        """Runs on the NatNet data thread: translate and hand over, never raising into the library's thread."""
        try:
            sample = self.translate(data_frame)
        except Exception as exc:  # an escaping error would silently kill natnet's receive thread
            self._fail(f"could not translate a NatNet frame ({type(exc).__name__}: {exc})", exc)
            return
        if sample is not None:
            self._deliver(sample)

    def translate(self, data_frame: Any) -> PoseSample | None:
        """A ``natnet.DataFrame`` -> the tracked body's ``PoseSample`` (None before the body was ever seen).

        Also counts frames lost on the network from gaps in the frame numbers.
        """
        frame_number = int(data_frame.prefix.frame_number)
        if self._last_frame_number is not None and frame_number > self._last_frame_number + 1:
            self._buffer.count_dropped(frame_number - self._last_frame_number - 1)
        self._last_frame_number = frame_number
        t_ns = self._device_clock.stamp(round(float(data_frame.suffix.timestamp) * 1e9))
        body = next((b for b in data_frame.rigid_bodies or () if b.id_num == self.rigid_body_id), None)
        if body is None:
            if self._last_valid is None:
                return None
            return PoseSample(t_ns=t_ns, pose=self._last_valid, valid=False)
        qx, qy, qz, qw = (float(v) for v in body.rot)
        orientation = np.array([qw, qx, qy, qz])
        position = np.asarray(body.pos, dtype=float) * self._scale
        unit = abs(float(np.linalg.norm(orientation)) - 1.0) <= _UNIT_TOLERANCE
        # NatNet before 2.6 has no validity flag: a unit quaternion is then the only evidence of tracking.
        valid = unit and (body.tracking_valid is None or bool(body.tracking_valid))
        if valid:
            pose = Pose(position=position, orientation=geometry.normalize(orientation))
            self._last_valid = pose
            return PoseSample(t_ns=t_ns, pose=pose, valid=True)
        reported = self._last_valid or Pose(position=position, orientation=orientation)
        return PoseSample(t_ns=t_ns, pose=reported, valid=False)
