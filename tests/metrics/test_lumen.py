"""Lumen segmentation on synthetic frames: dark ellipses with bright walls in speckle (the oracle is the ellipse)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sonorepro.metrics.errors import ImageMismatchError
from sonorepro.metrics.lumen import WALL_SEARCH_MM, measure_walls, segment_lumens

MM = (40.0 / 256, 38.0 / 256)


def _frame(
    ellipses: list[tuple[float, float, float, float]],
    seed: int = 0,
    wall: bool = True,
    fill: float = 0.015,
    wall_echo: float = 3.0,
) -> np.ndarray:
    """Log-compressed speckle with depth falloff; each ellipse (depth, lateral, half_width, half_height) in mm is
    a lumen of echogenicity ``fill`` (anechoic by default), with a bright wall of echogenicity ``wall_echo`` on its
    boundary when ``wall``."""
    rng = np.random.default_rng(seed)
    rows, cols = 256, 256
    field = rng.normal(size=(2, rows, cols))
    re, im = (cv2.GaussianBlur(f, (0, 0), 1.2) for f in field)
    amplitude = np.hypot(re, im)
    amplitude /= amplitude.mean()
    depth = (np.arange(rows)[:, None] + 0.5) * MM[0]
    lateral = (np.arange(cols)[None, :] + 0.5) * MM[1]
    echo = np.ones((rows, cols)) * (1.0 - 0.3 * depth / 40.0)
    for d, lat, a, b in ellipses:
        rho = np.sqrt(((depth - d) / b) ** 2 + ((lateral - lat) / a) ** 2)
        echo[rho < 1.0] = fill
        if wall:
            echo += wall_echo * np.exp(-(((rho - 1.0) * min(a, b) / 0.22) ** 2))
    grey = 102.0 * np.log10(np.maximum(echo * amplitude, 1e-6)) + 120.0
    return np.clip(grey, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("a", "b"), [(4.0, 4.0), (5.5, 1.8), (2.0, 2.0), (3.0, 1.2)])
def test_area_and_position_track_the_drawn_ellipse(a: float, b: float) -> None:
    lumens = segment_lumens(_frame([(15.0, 19.0, a, b), (18.0, 31.0, 3.0, 3.0)]), MM)
    vein = min(lumens, key=lambda lumen: abs(lumen.lateral_mm - 19.0))
    assert vein.walled
    # Grown to the wall's ridge, which the smoothing pulls outwards (tissue outside is brighter than the lumen):
    # measured 1.12 to 1.41 times the drawn area on these frames, the smallest vessel the most.
    assert np.pi * a * b <= vein.area_mm2 <= 1.45 * np.pi * a * b
    assert (vein.depth_mm, vein.lateral_mm) == pytest.approx((15.0, 19.0), abs=0.3)
    assert (vein.half_width_mm, vein.half_height_mm) == pytest.approx((a, b), abs=0.6)


def test_without_walls_the_lumen_is_the_dark_core() -> None:
    (lumen,) = segment_lumens(_frame([(15.0, 19.0, 4.0, 4.0)], wall=False), MM)
    assert not lumen.walled
    assert lumen.area_mm2 == pytest.approx(np.pi * 16.0, rel=0.1)


def test_speckle_alone_has_no_lumen_and_edge_vessels_are_dropped() -> None:
    assert segment_lumens(_frame([]), MM) == []
    assert segment_lumens(_frame([(15.0, 0.5, 3.0, 3.0)]), MM) == []  # cut by the frame's left edge


def test_a_blank_frame_has_no_lumen() -> None:
    assert segment_lumens(np.zeros((64, 64), dtype=np.uint8), MM) == []


@pytest.mark.parametrize(
    ("frame", "spacing", "message"),
    [
        (np.zeros((4, 64), dtype=np.uint8), MM, "8x8"),
        (np.zeros((2, 64, 64), dtype=np.uint8), MM, "one grey frame"),
        (np.zeros((64, 64), dtype=np.uint8), (0.1, 0.0), "positive spacings"),
        (np.zeros((64, 64), dtype=np.uint8), (0.1,), "positive spacings"),
    ],
)
def test_bad_inputs_are_refused(frame: np.ndarray, spacing: tuple[float, ...], message: str) -> None:
    with pytest.raises(ImageMismatchError, match=message):
        segment_lumens(frame, spacing)


VENOUS_WALL = 6.0  # a little weaker than the simulator's specular venous wall (7 times tissue)


def _walls(frame: np.ndarray, depth: float, lateral: float = 19.0, reach: float = 6.0):
    return measure_walls(
        frame,
        MM,
        lateral_mm=lateral,
        half_band_mm=1.0,
        centre_mm=depth,
        near_limit_mm=depth - reach,
        far_limit_mm=depth + reach,
    )


ANECHOIC, HYPOECHOIC = (0.015, (0.0, 0.15)), (0.3, (0.25, 0.8))


# A hypoechoic lumen 1.6 mm across is mostly its walls' blur at this resolution: the anechoic one is still measured.
@pytest.mark.parametrize(
    ("half_height", "fill", "levels"),
    [(3.5, *ANECHOIC), (1.5, *ANECHOIC), (0.8, *ANECHOIC), (3.5, *HYPOECHOIC), (1.5, *HYPOECHOIC)],
)
def test_walls_give_the_anteroposterior_diameter_of_an_anechoic_or_hypoechoic_lumen(
    half_height: float, fill: float, levels: tuple[float, float]
) -> None:
    span = _walls(_frame([(15.0, 19.0, 4.0, half_height)], fill=fill, wall_echo=VENOUS_WALL), 15.0)
    assert span is not None
    assert span.open
    # The walls are drawn centred on the ellipse: their ridges are its top and bottom, within about a pixel.
    assert span.near_wall_mm == pytest.approx(15.0 - half_height, abs=0.25)
    assert span.far_wall_mm == pytest.approx(15.0 + half_height, abs=0.25)
    assert span.ap_diameter_mm == pytest.approx(2.0 * half_height, abs=0.3)
    assert levels[0] <= span.lumen_level <= levels[1]  # anechoic blood vs a hypoechoic filling


@pytest.mark.parametrize("start_offset", [0.0, 0.2, -0.3])
def test_touching_walls_are_one_ridge_and_read_closed(start_offset: float) -> None:
    # A collapsed vein: its two walls drawn on one line.
    frame = _frame([(15.0, 19.0, 5.0, 0.02)], wall_echo=VENOUS_WALL)
    span = _walls(frame, 15.0 + start_offset, reach=0.8)
    assert span is not None
    assert not span.open
    assert span.ap_diameter_mm == 0.0
    assert span.near_wall_mm == span.far_wall_mm == pytest.approx(15.0, abs=0.25)


def test_a_lone_wall_or_plain_speckle_is_no_measurement() -> None:
    # A wall found on one side only, away from where the search started, is not a collapse.
    lone = _frame([(15.0, 19.0, 5.0, 0.02)], wall_echo=VENOUS_WALL)
    assert _walls(lone, 17.0, reach=WALL_SEARCH_MM) is None
    assert _walls(_frame([]), 15.0, reach=WALL_SEARCH_MM) is None
    assert _walls(np.zeros((256, 256), dtype=np.uint8), 15.0) is None
