"""Clarius Cast (``pyclariuscast``, loaded from a folder the site configures) as an ``UltrasoundSource``.

``pyclariuscast`` is not on PyPI: Clarius ships it with ``libcast`` in the Cast API release
(https://github.com/clariusdev/cast, "Releases"). The site extracts it into a folder and sets
``ultrasound.library_dir`` in the device config to it.

Frames arrive through ``newProcessedImage(image, width, height, sz, micronsPerPixel, timestamp, angle, imu)`` on
the library's own thread. The callback copies the bytes into a grey ``uint8`` image (the processed image is 32-bit
BGRA, 4 bytes per pixel, or already 8-bit grey) and hands it over through a lock-protected bounded buffer that
drops the oldest frame when the consumer falls behind; it never waits on the consumer. The probe's own time
stamp is mapped onto the monotonic clock.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import importlib.util
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sonorepro.hardware.drivers._streams import DeviceClockMapper, StreamingDevice
from sonorepro.hardware.interfaces import DeviceError, UltrasoundFrame

ChannelOrder = Literal["bgra", "rgba"]

_INSTALL_HINT = (
    "download the Clarius Cast API for your platform from https://github.com/clariusdev/cast/releases, extract "
    "pyclariuscast (and libcast) into a folder and set ultrasound.library_dir in the device config to that folder"
)
_loaded: dict[Path, ModuleType] = {}
_load_lock = threading.Lock()
# ctypes handles of libcast, kept alive for the life of the process: pyclariuscast resolves its symbols from it.
_libcast_handles: list[ctypes.CDLL] = []


def load_pyclariuscast(library_dir: str | Path) -> ModuleType:
    """Import ``pyclariuscast`` from ``library_dir`` (once per folder), preloading ``libcast`` on Linux.

    Raises ``DeviceError`` saying what to install and where to point the config when it is not there.
    """
    folder = Path(library_dir).expanduser().resolve()
    with _load_lock:
        if folder in _loaded:
            return _loaded[folder]
        if not folder.is_dir():
            raise DeviceError(f"the Clarius library folder {folder} does not exist; {_INSTALL_HINT}")
        libcast = folder / "libcast.so"
        if sys.platform.startswith("linux") and libcast.exists():
            try:
                _libcast_handles.append(ctypes.CDLL(str(libcast), mode=ctypes.RTLD_GLOBAL))
            except OSError as exc:
                raise DeviceError(f"cannot load {libcast}: {exc}; is it the build for this platform?") from exc
        spec = importlib.machinery.PathFinder.find_spec("pyclariuscast", [str(folder)])
        if spec is None or spec.loader is None:
            raise DeviceError(f"pyclariuscast was not found in {folder}; {_INSTALL_HINT}")
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except (ImportError, OSError) as exc:
            raise DeviceError(f"pyclariuscast in {folder} failed to load ({exc}); {_INSTALL_HINT}") from exc
        _loaded[folder] = module
        return module


def decode_processed_image(
    data: bytes | memoryview, width: int, height: int, size: int, order: ChannelOrder = "bgra"
) -> NDArray[np.uint8]:
    """A Cast processed image -> grey ``uint8`` shape (height, width), row 0 at the transducer face.

    Parameters
    ----------
    data : bytes
        The image bytes, row-major from the top row.
    width, height : int
        Pixels.
    size : int
        Bytes in the image; ``size / (width * height)`` is the bytes per pixel: 4 (colour, ``order``) or 1 (grey).
    order : "bgra" or "rgba"
        Channel order of 4-byte pixels.

    Colour is reduced with the ITU-R BT.601 luma weights, which leave a grey B-mode image unchanged.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    pixels = width * height
    if size % pixels != 0 or size // pixels not in (1, 4):
        raise ValueError(f"expected 1 or 4 bytes per pixel for {width}x{height}, got {size} bytes")
    if len(data) < size:
        raise ValueError(f"image buffer holds {len(data)} bytes, header says {size}")
    raw = np.frombuffer(data, dtype=np.uint8, count=size)
    if size == pixels:
        return raw.reshape(height, width).copy()
    pixels4 = raw.reshape(height, width, 4)
    red, blue = (pixels4[..., 2], pixels4[..., 0]) if order == "bgra" else (pixels4[..., 0], pixels4[..., 2])
    # Integer BT.601 (0.299, 0.587, 0.114) in 1/256 steps, rounded; the largest sum, 256 * 255 + 128, fits uint16.
    grey = (
        77 * red.astype(np.uint16) + 150 * pixels4[..., 1].astype(np.uint16) + 29 * blue.astype(np.uint16) + 128
    ) >> 8
    return grey.astype(np.uint8)


class ClariusUltrasound(StreamingDevice[UltrasoundFrame]):
    """A Clarius probe streaming over Wi-Fi through the Cast API.

    Parameters
    ----------
    library_dir : str or Path
        Folder holding ``pyclariuscast`` (and ``libcast``).
    probe_ip : str
        The probe's address (shown in the Clarius App when Cast is enabled).
    probe_port : int
        The probe's Cast port (also shown in the App).
    width, height : int
        Size of the processed image the library renders, pixels.
    security_dir : str or Path
        Folder where the library keeps its security keys (created if missing).
    channel_order : "bgra" or "rgba"
        Byte order of the library's 4-byte pixels.
    buffer_size : int
        Frames held between two ``drain()`` calls before the oldest are dropped.
    clock_ns : callable
        The monotonic clock.
    """

    def __init__(
        self,
        library_dir: str | Path,
        probe_ip: str,
        probe_port: int,
        *,
        width: int = 640,
        height: int = 480,
        security_dir: str | Path = "~/.sonorepro/clarius",
        channel_order: ChannelOrder = "bgra",
        buffer_size: int = 8,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if not 0 < probe_port < 65536:
            raise ValueError(f"probe_port must be in 1..65535, got {probe_port}")
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        super().__init__(f"Clarius probe at {probe_ip}:{probe_port}", buffer_size=buffer_size, clock_ns=clock_ns)
        self._library_dir = Path(library_dir)
        self._ip = probe_ip
        self._port = probe_port
        self._size = (width, height)
        self._security_dir = Path(security_dir).expanduser()
        self._order: ChannelOrder = channel_order
        self._caster: Any = None
        self._device_clock = DeviceClockMapper(clock_ns)
        self._frozen = False

    @property
    def frozen(self) -> bool:
        """True while the sonographer has frozen imaging in the Clarius App (no frames arrive)."""
        return self._frozen

    def _open(self) -> None:
        module = load_pyclariuscast(self._library_dir)
        self._device_clock.reset()
        self._security_dir.mkdir(parents=True, exist_ok=True)
        caster = module.Caster(
            self._on_processed_image,
            self._on_raw_image,
            self._on_spectrum,
            self._on_imu,
            self._on_freeze,
            self._on_button,
        )
        try:
            if not caster.init(str(self._security_dir), *self._size):
                raise DeviceError(f"Clarius Cast failed to initialise (security keys in {self._security_dir})")
            if not caster.connect(self._ip, self._port, "research"):
                raise DeviceError(
                    f"cannot connect to the Clarius probe at {self._ip}:{self._port}; join the probe's Wi-Fi, "
                    "enable Cast in the Clarius App and copy its IP and port into the device config"
                )
        except BaseException:
            caster.destroy()
            raise
        self._caster = caster

    def _close(self) -> None:
        caster, self._caster = self._caster, None
        if caster is not None:
            try:
                caster.disconnect()
            finally:
                caster.destroy()

    # Library callbacks (the library's thread): never block, never raise into the library. ---------------------
    def _on_processed_image(
        self,
        image: Any,
        width: int,
        height: int,
        sz: int,
        microns_per_pixel: float,
        timestamp: int,
        angle: float,
        imu: Any,
    ) -> None:
        try:
            frame = self._to_frame(image, width, height, sz, microns_per_pixel, timestamp)
        except ValueError as exc:
            # A format we cannot decode will not fix itself: end the stream with the reason.
            self._fail(f"undecodable Cast image ({exc})", exc)
            return
        except Exception as exc:  # an error escaping into libcast's thread would be lost: surface it
            self._fail(f"could not hand over a Cast image ({type(exc).__name__}: {exc})", exc)
            return
        self._deliver(frame)

    def _to_frame(
        self, image: Any, width: int, height: int, sz: int, microns_per_pixel: float, timestamp: int
    ) -> UltrasoundFrame:
        grey = decode_processed_image(image, int(width), int(height), int(sz), self._order)
        spacing_mm = float(microns_per_pixel) / 1000.0
        if not spacing_mm > 0.0:
            raise ValueError(f"no pixel spacing (micronsPerPixel={microns_per_pixel})")
        return UltrasoundFrame(
            t_ns=self._device_clock.stamp(int(timestamp)), image=grey, mm_per_pixel=(spacing_mm, spacing_mm)
        )

    def _on_raw_image(self, *args: Any) -> None:
        """Pre-scan-converted data: not used (sonorepro records the processed image)."""

    def _on_spectrum(self, *args: Any) -> None:
        """Doppler/M-mode spectra: not used."""

    def _on_imu(self, *args: Any) -> None:
        """Probe IMU: not used (the tracker gives the pose)."""

    def _on_freeze(self, frozen: bool) -> None:
        self._frozen = bool(frozen)

    def _on_button(self, button: int, clicks: int) -> None:
        """Probe buttons: not used."""
