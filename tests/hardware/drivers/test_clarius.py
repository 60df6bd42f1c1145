"""Clarius Cast driver with a fake pyclariuscast module loaded from a folder, as the real one is."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

from sonorepro.hardware.drivers.clarius import ClariusUltrasound, decode_processed_image, load_pyclariuscast
from sonorepro.hardware.drivers.testing import bgra_bytes, write_fake_pyclariuscast
from sonorepro.hardware.interfaces import DeviceError, DeviceNotConnectedError


@pytest.fixture
def library(tmp_path: Path) -> tuple[Path, ModuleType]:
    folder = tmp_path / "cast"
    write_fake_pyclariuscast(folder)
    return folder, load_pyclariuscast(folder)


def make_probe(folder: Path, tmp_path: Path, **kwargs: object) -> ClariusUltrasound:
    return ClariusUltrasound(folder, "192.0.2.30", 5828, security_dir=tmp_path / "keys", **kwargs)  # type: ignore[arg-type]


def test_frames_are_decoded_to_grey_with_their_spacing(library: tuple[Path, ModuleType], tmp_path: Path) -> None:
    folder, module = library
    grey = np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8)
    # Wi-Fi latency varies (3, 9, 4 ms); the stamps keep the probe's own 40 ms spacing.
    arrivals = iter([5_003_000_000, 5_049_000_000, 5_084_000_000])
    with make_probe(folder, tmp_path, clock_ns=lambda: next(arrivals)) as probe:
        caster = module.instances[-1]
        assert caster.connected_to == ("192.0.2.30", 5828, "research")
        for k in range(3):
            caster.emit(bgra_bytes(grey), 64, 48, 64 * 48 * 4, 150.0, 5_000_000_000 + k * 40_000_000)
        frames = probe.drain()
        assert len(frames) == 3
        np.testing.assert_array_equal(frames[0].image, grey)  # grey B-mode survives the colour round trip
        assert frames[0].image.dtype == np.uint8
        assert frames[0].image.shape == (48, 64)
        assert frames[0].mm_per_pixel == (0.15, 0.15)
        np.testing.assert_allclose(np.diff([f.t_ns for f in frames]), 40_000_000, atol=1)
        assert probe.latest() == frames[-1]
    assert caster.connected_to is None
    assert caster.destroyed
    with pytest.raises(DeviceNotConnectedError):
        probe.drain()


def test_colour_decoding_matches_opencv() -> None:
    bgra = np.random.default_rng(1).integers(0, 256, (30, 40, 4), dtype=np.uint8)
    ours = decode_processed_image(bgra.tobytes(), 40, 30, 40 * 30 * 4, "bgra")
    oracle = cv2.cvtColor(bgra, cv2.COLOR_BGRA2GRAY)
    assert np.max(np.abs(ours.astype(int) - oracle.astype(int))) <= 1
    rgba = bgra[..., [2, 1, 0, 3]].copy()
    np.testing.assert_array_equal(decode_processed_image(rgba.tobytes(), 40, 30, 40 * 30 * 4, "rgba"), ours)


def test_one_byte_per_pixel_images_pass_through() -> None:
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4)
    np.testing.assert_array_equal(decode_processed_image(grey.tobytes(), 4, 3, 12), grey)
    with pytest.raises(ValueError, match="bytes per pixel"):
        decode_processed_image(grey.tobytes(), 4, 3, 24)


def test_slow_consumer_loses_the_oldest_frames_not_the_library_thread(
    library: tuple[Path, ModuleType], tmp_path: Path
) -> None:
    folder, module = library
    with make_probe(folder, tmp_path, buffer_size=4) as probe:
        caster = module.instances[-1]
        for k in range(10):
            caster.emit(bgra_bytes(np.full((8, 8), k, np.uint8)), 8, 8, 256, 100.0, 1_000 + k * 40_000_000)
        frames = probe.drain()
    assert [int(f.image[0, 0]) for f in frames] == [6, 7, 8, 9]
    assert probe.dropped == 6


def test_undecodable_frame_is_surfaced(library: tuple[Path, ModuleType], tmp_path: Path) -> None:
    folder, module = library
    with make_probe(folder, tmp_path) as probe:
        module.instances[-1].emit(b"\x00" * 10, 8, 8, 10, 100.0, 1)
        assert not probe.connected
        with pytest.raises(DeviceError, match="undecodable Cast image"):
            probe.drain()


def test_unreachable_probe_says_what_to_do(
    library: tuple[Path, ModuleType], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder, module = library
    monkeypatch.setattr(module, "REACHABLE", False)
    probe = make_probe(folder, tmp_path)
    with pytest.raises(DeviceError, match="enable Cast in the Clarius App"):
        probe.connect()
    assert module.instances[-1].destroyed
    assert not probe.connected


def test_missing_library_says_what_to_install(tmp_path: Path) -> None:
    with pytest.raises(DeviceError, match=r"clariusdev/cast/releases.*ultrasound\.library_dir"):
        load_pyclariuscast(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DeviceError, match="pyclariuscast was not found"):
        make_probe(tmp_path / "empty", tmp_path).connect()
