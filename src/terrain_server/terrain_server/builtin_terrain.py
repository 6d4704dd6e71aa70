"""Deterministic built-in terrain: a karst mountain ridge like Ucka around the home point.

The surface is a sum of
- a summit mound elongated along a ridge trending NNW-SSE (Ucka's main ridge), with a
  steep eastern (seaward) flank and a gentler western one; its height is ``relief``,
  reached far down the flanks (about two thirds of it within 1 km of the crest);
- band-limited fractal relief (spurs, gullies, knolls) and a ridged component for sharp
  secondary crests, tapered to zero at the summit;
- dolines: closed bowl-shaped depressions 30 to 100 m across and 3 to 20 m deep, scattered
  at about 25 per km^2 wherever the ground is gentle enough for them to stay closed.

Everything is anchored in the world frame, not in the grid: the random fields live on a
fixed periodic 8 km tile around the home point and the dolines come from one catalogue,
so the same seed gives the same ground on any grid (and any resolution). A soft ceiling
sloping down from the home point keeps the home point the highest point of the area (the
paper's operators stood on the highest point); heights are returned in the map frame,
i.e. relative to the ground at the home point (0, 0).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from sar_common.grid import GridSpec

HOME_ALTITUDE_AMSL = 1180.0  # [m] ground at the paper's home point on the Ucka ridge (DEM ~1.1-1.3 km)
DEFAULT_RELIEF = 400.0       # [m]

_RIDGE_AZIMUTH = math.radians(-20.0)  # ridge axis direction, clockwise from north (NNW)
_FLANK_EAST = 850.0          # [m] e-folding width of the steep seaward flank
_FLANK_WEST = 1500.0         # [m] gentler inland flank
_ALONG_RIDGE = 2600.0        # [m] fall-off of the crest along the ridge
_TILE_CELLS = 1024
_TILE_SPACING = 8.0          # [m]; the tile spans 8192 m and repeats beyond
_NOISE_AMPLITUDE = 0.075     # rms of the fractal relief, times relief
_RIDGED_AMPLITUDE = 0.03     # amplitude of the ridged component, times relief
_SPECTRAL_SLOPE = 1.8        # amplitude ~ wavenumber**-1.8
_SHORTEST = 60.0             # [m] wavelength where the fractal relief rolls off
_SUMMIT_CLEAR = 300.0        # [m] radius of the smooth summit dome (the noise fades out inside)
_SUMMIT_BUMP = (10.0, 150.0)  # [m] height and width of the summit knoll
_CEILING_SLOPE = 0.03        # the ground stays below -slope * r from the home point
_CEILING_SOFTNESS = 4.0      # [m]
_DOLINE_DENSITY = 25e-6      # candidates per m^2
_DOLINE_RADIUS = (15.0, 50.0)    # [m]
_DOLINE_DEPTH = (3.0, 20.0)      # [m]
_DOLINE_HOME_CLEAR = 120.0       # [m] no doline this close to the home point


def generate_karst_terrain(grid: GridSpec, seed: int, relief: float = DEFAULT_RELIEF) -> np.ndarray:
    """Map-frame heights [m] at the cell centres of ``grid`` (home ground at (0, 0) is z = 0)."""
    if not (math.isfinite(relief) and relief > 0):
        raise ValueError(f"relief must be positive and finite, got {relief}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    x, y = grid.meshgrid()
    fields = _NoiseTile(int(seed))
    z = _base(x, y, fields, relief)
    _add_dolines(z, grid, _closed_dolines(_near_grid(_doline_catalogue(int(seed)), grid), fields, relief))
    z0 = float(_base(np.zeros(1), np.zeros(1), fields, relief)[0])
    return _soft_ceiling(z - z0, np.hypot(x, y)) - _soft_ceiling(np.zeros(1), np.zeros(1))[0]


class _NoiseTile:
    """Two independent band-limited random fields on one periodic world tile."""

    def __init__(self, seed: int) -> None:
        rng = np.random.default_rng([seed, 0x4B41525354])  # "KARST": keeps streams apart from other users
        n = _TILE_CELLS
        k = np.fft.fftfreq(n, d=_TILE_SPACING)
        kx, ky = np.meshgrid(k, k)
        kk = np.hypot(kx, ky)
        safe = np.where(kk > 0, kk, 1.0)
        # Terrain-like power law (spectral exponent 2 * _SPECTRAL_SLOPE) between 1.6 km and ~60 m.
        amp = safe ** (-_SPECTRAL_SLOPE) * np.exp(-((1.0 / 1600.0) / safe) ** 4) * np.exp(-(safe * _SHORTEST) ** 2)
        amp[kk == 0] = 0.0
        spectrum = amp * (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
        field = np.fft.ifft2(spectrum)
        # Real and imaginary parts are independent fields of the same spectrum.
        self.fractal = field.real / field.real.std()
        ridged_amp = np.exp(-(((safe - 1.0 / 500.0) / (1.0 / 900.0)) ** 2))
        ridged_amp[kk == 0] = 0.0
        ridged = np.fft.ifft2(ridged_amp * (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))).imag
        ridged /= ridged.std()
        self.ridged = 1.0 - 2.0 * np.minimum(np.abs(ridged), 2.0)  # sharp crests where the field crosses 0
        self.ridged -= self.ridged.mean()
        self.rng_seed = seed

    def sample(self, field: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Cubic-spline value of a tile field at world points (periodic beyond the tile)."""
        half = _TILE_CELLS * _TILE_SPACING / 2.0
        col = (np.asarray(x) + half) / _TILE_SPACING
        row = (np.asarray(y) + half) / _TILE_SPACING
        pad = 12  # spline prefilter edge effects decay ~0.27**pad, far below a millimetre
        c0 = int(math.floor(np.min(col))) - pad
        r0 = int(math.floor(np.min(row))) - pad
        c1 = int(math.ceil(np.max(col))) + pad + 1
        r1 = int(math.ceil(np.max(row))) + pad + 1
        block = np.take(np.take(field, np.arange(r0, r1), axis=0, mode="wrap"), np.arange(c0, c1), axis=1, mode="wrap")
        out = ndimage.map_coordinates(block, [np.ravel(row) - r0, np.ravel(col) - c0], order=3, mode="nearest")
        return out.reshape(np.shape(x))


def _ridge_frame(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(along-ridge, across-ridge towards ENE) coordinates [m]."""
    along_e, along_n = math.sin(_RIDGE_AZIMUTH), math.cos(_RIDGE_AZIMUTH)
    u = x * along_e + y * along_n
    v = x * along_n - y * along_e
    return u, v


def _base(x: np.ndarray, y: np.ndarray, fields: _NoiseTile, relief: float) -> np.ndarray:
    """Mound plus fractal and ridged relief, AMSL-free (an arbitrary constant is removed later)."""
    u, v = _ridge_frame(x, y)
    flank = np.where(v > 0, _FLANK_EAST, _FLANK_WEST)
    mound = -relief * (1.0 - np.exp(-((v / flank) ** 2) - (u / _ALONG_RIDGE) ** 2))
    r2 = x * x + y * y
    taper = 1.0 - np.exp(-((r2 / _SUMMIT_CLEAR**2) ** 2))
    knoll = _SUMMIT_BUMP[0] * np.exp(-r2 / (2.0 * _SUMMIT_BUMP[1] ** 2))
    rough = _NOISE_AMPLITUDE * fields.sample(fields.fractal, x, y) + _RIDGED_AMPLITUDE * fields.sample(fields.ridged, x, y)
    return mound + knoll + relief * taper * rough


def _doline_catalogue(seed: int) -> np.ndarray:
    """Non-overlapping doline candidates of the whole tile: rows (x, y, a, b, angle, depth)."""
    rng = np.random.default_rng([seed, 0x444F4C494E45])  # "DOLINE"
    span = _TILE_CELLS * _TILE_SPACING
    count = rng.poisson(_DOLINE_DENSITY * span * span)
    cx = rng.uniform(-span / 2, span / 2, count)
    cy = rng.uniform(-span / 2, span / 2, count)
    radius = rng.uniform(*_DOLINE_RADIUS, count)
    aspect = rng.uniform(0.7, 1.0, count)
    angle = rng.uniform(0.0, math.pi, count)
    depth = np.clip(radius * rng.uniform(0.15, 0.45, count), *_DOLINE_DEPTH)
    # Greedy non-overlap in catalogue order (grid independent): cell hashing keeps it linear.
    cell = 2.0 * _DOLINE_RADIUS[1]
    keep = np.zeros(count, dtype=bool)
    buckets: dict[tuple[int, int], list[int]] = {}
    for i in range(count):
        if math.hypot(cx[i], cy[i]) < _DOLINE_HOME_CLEAR + radius[i]:
            continue
        key = (int(cx[i] // cell), int(cy[i] // cell))
        clash = False
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in buckets.get((key[0] + dx, key[1] + dy), ()):
                    if math.hypot(cx[i] - cx[j], cy[i] - cy[j]) < 1.1 * (radius[i] + radius[j]):
                        clash = True
                        break
                if clash:
                    break
            if clash:
                break
        if not clash:
            keep[i] = True
            buckets.setdefault(key, []).append(i)
    return np.column_stack([cx, cy, radius, radius * aspect, angle, depth])[keep]


def _near_grid(dolines: np.ndarray, grid: GridSpec) -> np.ndarray:
    x_min, x_max, y_min, y_max = grid.extent
    a = dolines[:, 2]
    near = (dolines[:, 0] + a >= x_min) & (dolines[:, 0] - a <= x_max)
    near &= (dolines[:, 1] + a >= y_min) & (dolines[:, 1] - a <= y_max)
    return dolines[near]


def _closed_dolines(dolines: np.ndarray, fields: _NoiseTile, relief: float) -> np.ndarray:
    """The dolines that form closed depressions on the ground they are carved into."""
    if not len(dolines):
        return dolines
    cx, cy, a, b, depth = dolines[:, 0], dolines[:, 1], dolines[:, 2], dolines[:, 3], dolines[:, 5]
    # A bowl stays a closed depression only where its steepest wall (1.54 depth / radius
    # for the (1 - s^2)^2 profile) beats the ground slope: keep those with room to spare.
    h = 5.0
    gx = (_base(cx + h, cy, fields, relief) - _base(cx - h, cy, fields, relief)) / (2 * h)
    gy = (_base(cx, cy + h, fields, relief) - _base(cx, cy - h, fields, relief)) / (2 * h)
    closed = 1.54 * depth / np.maximum(a, b) > 1.6 * np.hypot(gx, gy)
    return dolines[closed]


def _add_dolines(z: np.ndarray, grid: GridSpec, dolines: np.ndarray) -> None:
    """Carve each doline into ``z`` in place, touching only the cells of its bounding box."""
    res = grid.resolution
    xs = grid.x_centers()
    ys = grid.y_centers()
    for cx, cy, a, b, angle, depth in dolines:
        c0 = max(int((cx - a - grid.origin_x) / res) - 1, 0)
        c1 = min(int((cx + a - grid.origin_x) / res) + 2, grid.width)
        r0 = max(int((cy - a - grid.origin_y) / res) - 1, 0)
        r1 = min(int((cy + a - grid.origin_y) / res) + 2, grid.height)
        if c1 <= c0 or r1 <= r0:
            continue
        dx = xs[None, c0:c1] - cx
        dy = ys[r0:r1, None] - cy
        ca, sa = math.cos(angle), math.sin(angle)
        s2 = ((dx * ca + dy * sa) / a) ** 2 + ((-dx * sa + dy * ca) / b) ** 2
        bowl = np.where(s2 < 1.0, (1.0 - s2) ** 2, 0.0)
        z[r0:r1, c0:c1] -= depth * bowl


def _soft_ceiling(z: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Smooth minimum of ``z`` and a cone falling from the home point: the summit stays highest."""
    ceiling = -_CEILING_SLOPE * r
    s = _CEILING_SOFTNESS
    return -s * np.logaddexp(-z / s, -ceiling / s)
