"""Segment vessel lumens in a B-mode frame: anechoic ones by darkness, filled ones by the wall around them.

A vessel lumen is dark (blood barely scatters) against speckled tissue whose brightness falls with depth. Each
row's median brightness estimates the tissue level at that depth (vessels take a minority of a row's columns), the
frame is smoothed over about a speckle grain so speckle minima do not read as lumen, and pixels darker than
``DARK_FRACTION`` of their row's tissue level are lumen candidates. A morphological opening removes speckle-sized
holes; the connected components that remain, away from the frame's sides and bottom (a vessel cut by the frame
edge has no measurable area), are the lumens' dark cores. A threshold puts a core's edge inside the lumen, where
the bright wall's blur begins, so each core is grown out to its wall's ridge (the vessel's boundary).

A lumen filled with echogenic thrombus is not dark, only outlined by its wall: ``segment_enclosed`` finds the
regions a bright wall encloses (bright pixels, gaps closed, then the holes). Both give each region's area and its
second-moment ellipse.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.metrics.errors import ImageMismatchError

DARK_FRACTION = 0.5
"""A pixel is lumen when darker than this fraction of its row's tissue level, 1: anechoic blood sits near zero,
tissue speckle averaged over a grain rarely falls below half its mean."""
SMOOTH_MM = 0.4
"""Gaussian smoothing sigma, mm: about one speckle grain of a 5-10 MHz linear probe."""
WALL_FRACTION = 1.3
"""A pixel is wall when brighter than this times the frame's tissue level (for ``segment_enclosed``), 1."""
WALL_SMOOTH_MM = 0.15
"""Smoothing for the wall search, mm: a wall is thin, keep it sharp."""
WALL_GAP_MM = 0.5
"""Gaps in a wall up to this size are closed before looking for what it encloses, mm (speckle breaks the wall)."""
MAX_ENCLOSED_MM2 = 300.0
"""An enclosed region larger than this is tissue between structures, not a vessel (a 20 mm wide lumen), mm^2."""
OPEN_MM = 0.5
"""Diameter of the opening that removes speckle-sized dark holes, mm."""
MIN_AREA_MM2 = 1.0
"""Smallest lumen kept, mm^2 (a 1.1 mm circle): smaller dark blobs are speckle or shadow, not a vessel."""
WALL_SEARCH_MM = 1.5
"""How far outside a dark core the vessel wall's ridge is looked for, mm (the wall's blur is about 0.5 mm)."""
WALL_CONTRAST = 1.0
"""A wall's ridge is at least this much brighter than the frame's tissue level, 1."""
HYPOECHOIC_FRACTION = 0.75
"""Threshold for a hypoechoic lumen (a vein filled with acute thrombus), relative to the row's tissue level, 1:
acute thrombus shows at 0.3-0.7 of the tissue around it, speckle averaged over a grain rarely below 0.75."""
MIN_TISSUE_LEVEL = 8.0
"""Rows whose tissue level (grey value) is below this carry no echo (no contact, beyond the penetration depth)."""


@dataclass(frozen=True)
class Lumen:
    """One dark region, in millimetres from the top-left of the frame (row 0 at the transducer face).

    Attributes
    ----------
    area_mm2 : float
        Pixel count times pixel area, mm^2.
    depth_mm, lateral_mm : float
        Centroid: depth below the probe face and distance from the frame's left edge, mm.
    half_height_mm, half_width_mm : float
        Semi-axes (along depth and lateral) of the ellipse with the region's second moments, mm.
    walled : bool
        A ring brighter than the frame's tissue level surrounds it: a vessel wall, not a dark patch of tissue.
    """

    area_mm2: float
    depth_mm: float
    lateral_mm: float
    half_height_mm: float
    half_width_mm: float
    walled: bool


def _odd(pixels: float) -> int:
    return max(3, round(pixels) | 1)


def _checked(frame: ArrayLike, mm_per_pixel: ArrayLike) -> tuple[NDArray[np.uint8], float, float]:
    image = np.asarray(frame)
    spacing = np.asarray(mm_per_pixel, dtype=np.float64)
    if image.ndim != 2 or min(image.shape) < 8:
        raise ImageMismatchError(f"expected one grey frame of shape (rows, cols) >= 8x8, got {image.shape}")
    if spacing.shape != (2,) or not np.all(np.isfinite(spacing) & (spacing > 0.0)):
        raise ImageMismatchError(f"expected mm_per_pixel as two positive spacings (row, col) in mm, got {spacing}")
    return image, float(spacing[0]), float(spacing[1])


def _smoothed(image: NDArray[np.uint8], row_mm: float, col_mm: float, sigma_mm: float) -> NDArray[np.float64]:
    blurred = cv2.GaussianBlur(image.astype(np.float32), (0, 0), sigmaX=sigma_mm / col_mm, sigmaY=sigma_mm / row_mm)
    return np.asarray(blurred, dtype=np.float64)


def _tissue_levels(smooth: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_], float]:
    """Per-row tissue level (rows, 1), which rows carry echo (rows,), and the whole frame's tissue level.

    Walls are judged against the whole frame's level, not their row's: a dark layer (fat) must not make any bright
    edge beside it look like a wall.
    """
    rows = np.median(smooth, axis=1, keepdims=True)
    echoing = rows[:, 0] >= MIN_TISSUE_LEVEL
    return rows, echoing, float(np.median(smooth[echoing])) if np.any(echoing) else np.inf


def _lumen(
    mask: NDArray[np.bool_], r0: int, c0: int, row_mm: float, col_mm: float, area_px: float, walled: bool
) -> Lumen:
    r, c = np.nonzero(mask)
    depth, lateral = (r + r0 + 0.5) * row_mm, (c + c0 + 0.5) * col_mm
    # A uniform ellipse with semi-axis a has variance a^2 / 4 along it (plus a pixel's own 1/12).
    return Lumen(
        area_mm2=float(area_px * row_mm * col_mm),
        depth_mm=float(depth.mean()),
        lateral_mm=float(lateral.mean()),
        half_height_mm=float(2.0 * np.sqrt(max(float(depth.var()) - row_mm**2 / 12.0, 0.0))),
        half_width_mm=float(2.0 * np.sqrt(max(float(lateral.var()) - col_mm**2 / 12.0, 0.0))),
        walled=walled,
    )


def _inside(stats_row: NDArray[np.int32], rows: int, cols: int) -> bool:
    """A component clear of the frame's sides and bottom (one cut by the frame edge has no measurable area)."""
    left, top, width, height = (int(v) for v in stats_row[:4])
    return left > 0 and left + width < cols and top + height < rows


def segment_lumens(
    frame: ArrayLike, mm_per_pixel: ArrayLike, *, dark_fraction: float = DARK_FRACTION, smooth_mm: float = SMOOTH_MM
) -> list[Lumen]:
    """The anechoic lumens of a B-mode frame (module doc).

    Parameters
    ----------
    frame : array_like, shape (rows, cols), uint8
        B-mode frame, row 0 at the transducer face.
    mm_per_pixel : array_like, shape (2,)
        Pixel spacing ``(row_spacing, col_spacing)``, mm.
    dark_fraction, smooth_mm : float
        Lumen threshold relative to the row's tissue level, and smoothing sigma (mm).

    Returns
    -------
    list of Lumen
        Largest first.
    """
    image, row_mm, col_mm = _checked(frame, mm_per_pixel)
    smooth = _smoothed(image, row_mm, col_mm, smooth_mm)
    tissue, echoing, level = _tissue_levels(smooth)
    dark = (smooth < dark_fraction * tissue) & echoing[:, None]
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_odd(OPEN_MM / col_mm), _odd(OPEN_MM / row_mm)))
    opened = cv2.morphologyEx(dark.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    rows, cols = image.shape
    pixel_mm = float(np.sqrt(row_mm * col_mm))  # the wall search treats pixels as square: spacings differ by < 10 %
    reach = int(np.ceil(WALL_SEARCH_MM / pixel_mm))
    lumens = []
    for label in range(1, count):
        if not _inside(stats[label], rows, cols):
            continue
        left, top, width, height = (int(v) for v in stats[label][:4])
        r0, r1 = max(top - reach - 1, 0), min(top + height + reach + 1, rows)
        c0, c1 = max(left - reach - 1, 0), min(left + width + reach + 1, cols)
        window = labels[r0:r1, c0:c1]
        core = window == label
        grown, area_px, walled = _grow_to_wall(core, (window == 0) | core, smooth[r0:r1, c0:c1], level, reach)
        if area_px * row_mm * col_mm >= MIN_AREA_MM2:
            lumens.append(_lumen(grown, r0, c0, row_mm, col_mm, area_px, walled))
    return sorted(lumens, key=lambda lumen: -lumen.area_mm2)


def segment_enclosed(frame: ArrayLike, mm_per_pixel: ArrayLike) -> list[Lumen]:
    """The regions a bright wall encloses: vessels whatever fills them (module doc).

    Parameters
    ----------
    frame : array_like, shape (rows, cols), uint8
        B-mode frame, row 0 at the transducer face.
    mm_per_pixel : array_like, shape (2,)
        Pixel spacing ``(row_spacing, col_spacing)``, mm.

    Returns
    -------
    list of Lumen
        Largest first, all ``walled``; the area is inside the wall's bright band (smaller than to its ridge).
    """
    image, row_mm, col_mm = _checked(frame, mm_per_pixel)
    smooth = _smoothed(image, row_mm, col_mm, WALL_SMOOTH_MM)
    _, echoing, level = _tissue_levels(smooth)
    wall = ((smooth > WALL_FRACTION * level) | ~echoing[:, None]).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_odd(WALL_GAP_MM / col_mm), _odd(WALL_GAP_MM / row_mm)))
    closed = cv2.morphologyEx(wall, cv2.MORPH_CLOSE, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(1 - closed, connectivity=4)
    rows, cols = image.shape
    lumens = []
    for label in range(1, count):
        area_mm2 = float(stats[label][4]) * row_mm * col_mm
        if (
            int(stats[label][1]) > 0
            and _inside(stats[label], rows, cols)
            and MIN_AREA_MM2 <= area_mm2 <= MAX_ENCLOSED_MM2
        ):
            lumens.append(_lumen(labels == label, 0, 0, row_mm, col_mm, float(stats[label][4]), True))
    return sorted(lumens, key=lambda lumen: -lumen.area_mm2)


def _grow_to_wall(
    core: NDArray[np.bool_],
    free: NDArray[np.bool_],
    smooth: NDArray[np.float64],
    level: float,
    reach: int,
) -> tuple[NDArray[np.bool_], float, bool]:
    """Grow a dark core out to the centre of its bright wall.

    The threshold puts the edge inside the lumen, where the wall's blur starts, but a vessel's boundary is its
    wall: the ring of pixels at distance k (in pixels) from the core with the brightest mean is the wall's ridge.
    The region is grown to it when that ring is a ridge (inside the search reach) brighter than ``WALL_CONTRAST``
    times the tissue ``level``, counting the ridge ring half.

    Returns
    -------
    (mask, area_px, walled) : the grown mask (ridge ring excluded), its area in pixels including half the ridge
    ring, and whether a wall was found.
    """
    distance = cv2.distanceTransform((~core).astype(np.uint8), cv2.DIST_L2, 5)
    rings = [free & (distance > k - 0.5) & (distance <= k + 0.5) for k in range(1, reach + 1)]
    means = [float(smooth[ring].mean()) if np.any(ring) else -np.inf for ring in rings]
    ridge = int(np.argmax(means))
    # A wall is a ridge: brighter than the tissue, and falling off again beyond it (not just tissue resumed).
    if ridge >= reach - 1 or not means[ridge] > WALL_CONTRAST * level:
        return core, float(np.count_nonzero(core)), False
    grown = core | (free & (distance <= ridge + 0.5))
    return grown, float(np.count_nonzero(grown)) + 0.5 * float(np.count_nonzero(rings[ridge])), True


@dataclass(frozen=True)
class WallSpan:
    """A vessel's anteroposterior extent between its wall echoes, along a vertical band through its centre.

    Attributes
    ----------
    near_wall_mm, far_wall_mm : float
        Depth below the probe face of the near (anterior) and far (posterior) wall's ridge, mm; equal when the
        walls touch.
    ap_diameter_mm : float
        ``far_wall_mm - near_wall_mm`` while a lumen separates the walls; 0 when they touch (coapted).
    open : bool
        A lumen, anechoic or hypoechoic, lies between two distinct wall ridges.
    lumen_level : float
        The lumen's brightness over its rows' tissue level, the lower quartile over its central half (0 anechoic
        blood, about 0.3-0.6 a hypoechoic filling, 1 as bright as tissue); NaN when closed.
    """

    near_wall_mm: float
    far_wall_mm: float
    ap_diameter_mm: float
    open: bool
    lumen_level: float


WALL_RIDGE = 1.5
"""A wall echo is a local maximum of the band profile at least this times the frame's tissue level, 1: the
specular venous wall is two to four times brighter than speckle averaged over a band (which rarely reaches 1.3).
The frame's level, not the row's: a wall pressed against a bright layer (a forearm vein under the skin) merges
with it, and that row's own level is bright."""
LUMEN_SPAN_FRACTION = 0.6
"""A lumen fills at least this fraction of the rows between its wall ridges (the rest is the walls' blur), 1."""
TOUCH_MM = 0.5
"""Walls seen as a single ridge touch only if the search started on it (within this of the start point), mm: a
ridge found on one side alone, away from the start, is one wall whose partner was not found, not a collapse."""
VALLEY_FRACTION = 0.6
"""Two wall ridges are apart (a lumen between them) when the profile between them falls below this fraction of the
dimmer ridge, 1: two blurred walls closer than the resolution merge into one ridge with at most a shallow dip."""
MAX_WALL_STEP_MM = 0.8
"""How far a wall may move between consecutive frames of a press and still be the same wall, mm (25 fps at up to
16 N/s: measured below 0.3 mm; beyond this the wall found is another structure)."""
BAND_FRACTION = 0.4
"""Half-width of the column band the profile averages, as a fraction of the vessel's half-width, 1 (the walls are
about horizontal there), between ``MIN_BAND_MM`` and ``MAX_BAND_MM``."""
MIN_BAND_MM = 0.3
MAX_BAND_MM = 2.0


def wall_profile(
    frame: ArrayLike, mm_per_pixel: ArrayLike, lateral_mm: float, half_band_mm: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """The frame's brightness along depth averaged over a vertical band, with each row's tissue level.

    Parameters
    ----------
    frame : array_like, shape (rows, cols), uint8
        B-mode frame, row 0 at the transducer face.
    mm_per_pixel : array_like, shape (2,)
        Pixel spacing ``(row_spacing, col_spacing)``, mm.
    lateral_mm, half_band_mm : float
        Band centre from the frame's left edge and its half-width, mm (at least one column is used).

    Returns
    -------
    (profile, tissue, level, row_mm) : profile (rows,) and tissue level (rows,) in grey values (the tissue level
    is 0 on rows without echo), the whole frame's tissue level, and the row spacing in mm.
    """
    image, row_mm, col_mm = _checked(frame, mm_per_pixel)
    smooth = _smoothed(image, row_mm, col_mm, WALL_SMOOTH_MM)
    tissue, echoing, level = _tissue_levels(smooth)
    cols = image.shape[1]
    c0 = int(np.clip(np.floor((lateral_mm - half_band_mm) / col_mm), 0, cols - 1))
    c1 = int(np.clip(np.ceil((lateral_mm + half_band_mm) / col_mm), c0 + 1, cols))
    return smooth[:, c0:c1].mean(axis=1), np.where(echoing, tissue[:, 0], 0.0), level, row_mm


def band_half_width_mm(half_width_mm: float) -> float:
    """Half-width of the profile band for a vessel of lateral half-width ``half_width_mm`` (mm), mm."""
    return float(np.clip(BAND_FRACTION * half_width_mm, MIN_BAND_MM, MAX_BAND_MM))


def measure_walls(
    frame: ArrayLike,
    mm_per_pixel: ArrayLike,
    *,
    lateral_mm: float,
    half_band_mm: float,
    centre_mm: float,
    near_limit_mm: float,
    far_limit_mm: float,
) -> WallSpan | None:
    """The wall echoes nearest above and below a point inside a vessel, and whether a lumen separates them.

    From ``centre_mm`` the band profile is searched upwards for the first wall echo (a local maximum brighter than
    ``WALL_RIDGE`` times its row's tissue level) no shallower than ``near_limit_mm``, and downwards for the first
    no deeper than ``far_limit_mm``. The walls are apart when the profile between them dips below
    ``VALLEY_FRACTION`` of the dimmer one; otherwise they touch (a collapsed vein's bright line, whose both sides
    the search then finds as one ridge).

    Parameters
    ----------
    frame : array_like, shape (rows, cols), uint8
        B-mode frame, row 0 at the transducer face.
    mm_per_pixel : array_like, shape (2,)
        Pixel spacing ``(row_spacing, col_spacing)``, mm.
    lateral_mm, half_band_mm : float
        The vessel's lateral centre from the frame's left edge, and the band's half-width, mm.
    centre_mm : float
        Depth of a point inside the vessel (its lumen, or the line of its touching walls), mm.
    near_limit_mm, far_limit_mm : float
        Shallowest depth for the near wall and deepest for the far wall, mm.

    Returns
    -------
    WallSpan or None
        None when no wall echo lies on either side within the limits (no vessel there).
    """
    profile, tissue, level, row_mm = wall_profile(frame, mm_per_pixel, lateral_mm, half_band_mm)
    rows = profile.size
    ridge = np.zeros(rows, dtype=bool)
    ridge[1:-1] = (profile[1:-1] >= profile[:-2]) & (profile[1:-1] >= profile[2:])
    ridge &= (tissue > 0.0) & (profile > WALL_RIDGE * level)
    centre = int(np.clip(round(centre_mm / row_mm - 0.5), 0, rows - 1))
    lo = int(np.clip(np.floor(near_limit_mm / row_mm), 0, rows - 1))
    hi = int(np.clip(np.ceil(far_limit_mm / row_mm), 0, rows - 1))
    above = np.flatnonzero(ridge[lo : centre + 1]) + lo
    below = np.flatnonzero(ridge[centre : hi + 1]) + centre
    if above.size == 0 or below.size == 0:
        # One side only: touching walls if the search started on that ridge's flank, else a wall is missing.
        found = above[-1:] if above.size else below[:1]
        if found.size == 0 or abs(int(found[0]) - centre) * row_mm > TOUCH_MM:
            return None
        depth = (int(found[0]) + 0.5) * row_mm
        return WallSpan(depth, depth, 0.0, False, float("nan"))
    near, far = int(above[-1]), int(below[0])
    if far - near >= 2:
        between = slice(near + 1, far)
        lumen = profile[between] < VALLEY_FRACTION * min(float(profile[near]), float(profile[far]))
        # The lumen's own brightness: the central half, clear of the walls' blur, against its rows' tissue level.
        quarter = (far - near) // 4
        core = slice(near + 1 + quarter, far - quarter)
        relative = profile[core] / np.maximum(tissue[core], 1.0)
        # A lumen fills the space between its walls and is darker than the layer it lies in: a dark layer between
        # two bright ones (fat between skin and fascia) is as bright as its own rows.
        if lumen.mean() >= LUMEN_SPAN_FRACTION and float(np.median(relative)) < HYPOECHOIC_FRACTION:
            # The lower quartile: a small lumen's centre still catches some of the walls' blur.
            level = float(np.percentile(relative, 25.0))
            return WallSpan((near + 0.5) * row_mm, (far + 0.5) * row_mm, (far - near) * row_mm, True, level)
    if (far - near) * row_mm > 2.0 * TOUCH_MM:
        return None  # two bright structures with tissue between them, not a vessel's walls
    # No lumen between them: the walls touch; the line is the ridge nearer the start (the other may be a layer's
    # echo the collapsed vein lies against).
    line = near if centre - near <= far - centre else far
    depth = (line + 0.5) * row_mm
    return WallSpan(depth, depth, 0.0, False, float("nan"))
