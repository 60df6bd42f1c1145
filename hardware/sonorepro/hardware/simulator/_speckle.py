"""Seeded random fields fixed in tissue coordinates, sampled into image pixels by affine warps.

Speckle is the interference of echoes from sub-resolution scatterers, so it belongs to the tissue, not to the
image: the same tissue point gives the same speckle wherever the probe sees it from. Here the complex echo field is
white complex Gaussian noise filtered by the point-spread function (axially short, laterally longer), on a grid of
lateral position y and undeformed depth z0, and a new independent slice every ``slice_spacing_m`` along the scan
direction x. Between two slices the field is ``cos(pi t / 2) A + sin(pi t / 2) B``: that keeps the field's variance
for any t, and decorrelates gradually as the probe slides (elevational beam width).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Float32Array = NDArray[np.float32]


@dataclass(frozen=True, slots=True)
class FieldGrid:
    """A regular grid in tissue coordinates: lateral ``y`` (columns) and undeformed depth ``z0`` (rows), in m."""

    y_min_m: float
    z_min_m: float
    step_m: float
    n_y: int
    n_z: int

    def affine_to(self, y0_m: float, dy_m: float, z0_m: float, dz_m: float) -> NDArray[np.float64]:
        """The 2x3 inverse affine map from output pixel (col, row) to grid index, for ``cv2.warpAffine``.

        Output column ``j`` samples lateral ``y0 + j dy``, output row ``i`` samples depth ``z0 + i dz`` (m).
        """
        s = self.step_m
        return np.array(
            [[dy_m / s, 0.0, (y0_m - self.y_min_m) / s], [0.0, dz_m / s, (z0_m - self.z_min_m) / s]], dtype=np.float64
        )


def sample(field: Float32Array, affine: NDArray[np.float64], rows: int, cols: int) -> Float32Array:
    """Bilinear samples of a (n_z, n_y, channels) field at the pixels of an output image (rows, cols, channels)."""
    out = cv2.warpAffine(
        field,
        affine,
        (cols, rows),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REFLECT_101,
    )
    return np.asarray(out, dtype=np.float32).reshape(rows, cols, -1)


class SpeckleVolume:
    """The complex echo field of a patient, generated slice by slice along x and cached.

    Parameters
    ----------
    grid
        Lateral-depth grid of every slice.
    slice_spacing_m
        Distance (m) along x between independent slices: about the elevational beam width.
    axial_sigma_m, lateral_sigma_m
        Standard deviations (m) of the Gaussian point-spread function in depth and laterally.
    seed
        Fixes every slice: slice ``k`` depends only on ``(seed, k)``.
    cache_slices
        How many slices to keep (a slide touches two at a time).
    """

    def __init__(
        self,
        grid: FieldGrid,
        *,
        slice_spacing_m: float,
        axial_sigma_m: float,
        lateral_sigma_m: float,
        seed: int,
        cache_slices: int = 6,
    ) -> None:
        self.grid = grid
        self.slice_spacing_m = slice_spacing_m
        self._sigma_px = (lateral_sigma_m / grid.step_m, axial_sigma_m / grid.step_m)
        self._seed = seed
        self._cache: OrderedDict[int, Float32Array] = OrderedDict()
        self._cache_slices = cache_slices
        self._scale: np.float32 | None = None  # unit mean power; the same for every slice of one grid and PSF

    def _slice(self, k: int) -> Float32Array:
        cached = self._cache.get(k)
        if cached is not None:
            self._cache.move_to_end(k)
            return cached
        # SeedSequence takes non-negative integers: fold negative slice indices into the upper half of 64 bits.
        rng = np.random.default_rng([self._seed, k % (1 << 63), 0x59EC])
        noise = rng.standard_normal((self.grid.n_z, self.grid.n_y, 2), dtype=np.float32)
        sx, sy = self._sigma_px
        blurred = np.asarray(
            cv2.GaussianBlur(noise, (0, 0), sigmaX=sx, sigmaY=sy, borderType=cv2.BORDER_REFLECT_101), dtype=np.float32
        )
        if self._scale is None:
            self._scale = np.float32(1.0 / math.sqrt(2.0 * float(np.mean(blurred**2))))
        blurred *= self._scale
        self._cache[k] = blurred
        if len(self._cache) > self._cache_slices:
            self._cache.popitem(last=False)
        return blurred

    def envelope(self, x_m: float, affine: NDArray[np.float64], rows: int, cols: int) -> Float32Array:
        """Echo amplitude (rows, cols), Rayleigh-distributed with unit mean power, at scan position ``x_m`` (m)."""
        u = x_m / self.slice_spacing_m
        k = math.floor(u)
        t = u - k
        a = sample(self._slice(k), affine, rows, cols)
        b = sample(self._slice(k + 1), affine, rows, cols)
        field = a * np.float32(math.cos(0.5 * math.pi * t)) + b * np.float32(math.sin(0.5 * math.pi * t))
        return np.sqrt(field[..., 0] ** 2 + field[..., 1] ** 2)


def structure_field(grid: FieldGrid, *, seed: int) -> Float32Array:
    """Static tissue structure on ``grid``, shape (n_z, n_y, 3), values about 0..1.

    Channel 0: fat septa, thin curved bright lines (the zero set of a smooth random field).
    Channel 1: muscle, scattered bright specks of perimysium seen in cross-section ("starry sky").
    Channel 2: thrombus, a blotchy low-frequency texture.
    """
    rng = np.random.default_rng([seed, 0x57C7])
    px = 1.0 / grid.step_m  # pixels per metre
    shape = (grid.n_z, grid.n_y)

    def smooth(sigma_lateral_m: float, sigma_axial_m: float) -> Float32Array:
        noise = rng.standard_normal(shape, dtype=np.float32)
        out = cv2.GaussianBlur(noise, (0, 0), sigmaX=sigma_lateral_m * px, sigmaY=sigma_axial_m * px)
        return out / np.float32(out.std() + 1e-12)

    septa_field = smooth(0.0025, 0.0012)
    septa = np.exp(-((septa_field / np.float32(0.12)) ** 2))
    specks_field = smooth(0.0004, 0.00015)
    specks = np.clip((specks_field - np.float32(1.6)) / np.float32(0.8), 0.0, 1.0)
    streaks = np.clip(smooth(0.004, 0.0002) - np.float32(1.2), 0.0, 1.0)  # faint fascicle planes, mostly lateral
    muscle = np.clip(specks + 0.5 * streaks, 0.0, 1.0)
    thrombus = np.clip(0.5 + 0.35 * smooth(0.0006, 0.0006), 0.0, 1.0)
    return np.ascontiguousarray(np.stack([septa, muscle, thrombus], axis=-1).astype(np.float32))
