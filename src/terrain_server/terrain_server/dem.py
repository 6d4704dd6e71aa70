"""GeoTIFF DEMs in any CRS, sampled onto the local ENU working grid.

Each ENU cell centre is taken to WGS84 (``GeoAnchor.to_geodetic``), then to the DEM's CRS
with pyproj and to fractional pixel coordinates through the inverse geotransform, so any
CRS (geographic like Copernicus GLO-30, projected like UTM, rotated geotransforms) goes
through the same path and grid convergence / scale factors are honoured exactly. Only
the window of the DEM under the grid is read. Where the DEM is much finer than the grid,
the window is read block-averaged by GDAL to about the grid's resolution first, so a
fine DEM is averaged rather than point-sampled (no aliasing); then it is interpolated
bilinearly. Heights stay in the DEM's vertical datum (GLO-30: EGM2008, i.e. above mean sea level).

Missing data: cells that touch a nodata pixel (or a NaN) and cells outside the raster are
missing. If more than ``max_missing_fraction`` of the required cells (normally the
flight area) is missing, loading is refused with a message that says which. Otherwise
every missing cell, margin included, is filled by harmonic (Laplace) interpolation from
its surroundings, which reproduces planes exactly and bridges small holes smoothly.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec

if TYPE_CHECKING:
    from pyproj import CRS

# rasterio, pyproj and scipy.sparse (a third of a second) are imported where a GeoTIFF is
# read: every terrain server imports this module, most start on the built-in terrain.

DEFAULT_MAX_MISSING_FRACTION = 0.05
FILL_BAND = 40  # [cells] beyond this distance from data, holes take the nearest value
PLAUSIBLE_ELEVATION = (-1000.0, 9000.0)  # [m]; values beyond mean a missing nodata tag or wrong units


class DemError(ValueError):
    """A DEM file that cannot serve the requested area; the message says why."""


@dataclass(frozen=True, eq=False)
class DemInfo:
    """What was read, for logs and reports."""

    path: str
    crs: str                  # e.g. "EPSG:4326"
    width: int                # [px] of the whole file
    height: int
    pixel_size: float         # [m], about, along the grid's x axis
    decimation: int           # source pixels averaged per read pixel (1 = none)
    missing_required: float   # fraction of the required cells that were missing (filled)
    filled_cells: int         # cells of the grid filled by interpolation

    def describe(self) -> str:
        text = f"GeoTIFF {self.path} ({self.crs}, {self.width} x {self.height} px, ~{self.pixel_size:.1f} m/px"
        if self.decimation > 1:
            text += f", averaged {self.decimation}x{self.decimation}"
        text += ")"
        if self.filled_cells:
            text += f", {self.filled_cells} cells filled ({100 * self.missing_required:.2f} % of the flight area)"
        return text


def load_geotiff(
    path: str | Path,
    anchor: GeoAnchor,
    grid: GridSpec,
    *,
    required: np.ndarray | None = None,
    max_missing_fraction: float = DEFAULT_MAX_MISSING_FRACTION,
) -> np.ndarray:
    """Elevation [m, DEM datum] at the centres of ``grid`` (ENU about ``anchor``), holes filled."""
    return read_geotiff(path, anchor, grid, required=required, max_missing_fraction=max_missing_fraction)[0]


def read_geotiff(
    path: str | Path,
    anchor: GeoAnchor,
    grid: GridSpec,
    *,
    required: np.ndarray | None = None,
    max_missing_fraction: float = DEFAULT_MAX_MISSING_FRACTION,
) -> tuple[np.ndarray, DemInfo]:
    """Like :func:`load_geotiff`, also returning a :class:`DemInfo`.

    ``required`` (bool, grid shape; default: every cell) marks the cells that must be
    covered by valid data, up to ``max_missing_fraction`` of them.
    """
    path = Path(path)
    if not 0.0 <= max_missing_fraction <= 1.0:
        raise ValueError(f"max_missing_fraction must be in [0, 1], got {max_missing_fraction}")
    if required is None:
        required = np.ones(grid.shape, dtype=bool)
    elif required.shape != grid.shape:
        raise ValueError(f"required mask shape {required.shape} != grid shape {grid.shape}")
    if not path.is_file():
        raise DemError(f"DEM file {path} does not exist")
    import rasterio
    import rasterio.errors

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            dataset = rasterio.open(path)
    except rasterio.errors.RasterioIOError as exc:
        raise DemError(f"DEM {path} is not a readable GeoTIFF: {exc}") from None
    with dataset:
        return _read(dataset, path, anchor, grid, required, max_missing_fraction)


def _read(dataset, path: Path, anchor: GeoAnchor, grid: GridSpec, required: np.ndarray,
          max_missing: float) -> tuple[np.ndarray, DemInfo]:
    import rasterio.errors
    from pyproj import CRS, Transformer
    from rasterio.enums import Resampling
    from rasterio.windows import Window

    if dataset.driver != "GTiff":
        raise DemError(f"DEM {path} is a {dataset.driver} raster, not a GeoTIFF")
    if dataset.count != 1:
        raise DemError(f"DEM {path} has {dataset.count} bands; a DEM GeoTIFF must have exactly one (elevation)")
    if dataset.crs is None or not dataset.crs.to_wkt():
        raise DemError(f"DEM {path} has no CRS: it is not georeferenced")
    if dataset.transform.is_identity or dataset.transform.determinant == 0:
        raise DemError(f"DEM {path} has no (or a degenerate) geotransform")
    try:
        crs = CRS.from_wkt(dataset.crs.to_wkt())
        to_dem = Transformer.from_crs(CRS.from_epsg(4326), crs, always_xy=True)
    except Exception as exc:  # noqa: BLE001 - pyproj raises several kinds
        raise DemError(f"DEM {path}: cannot use its CRS ({exc})") from None

    x, y = grid.meshgrid()
    lat, lon, _ = anchor.to_geodetic(x, y)
    with np.errstate(all="ignore"):
        east, north = to_dem.transform(lon, lat, errcheck=False)
    inverse = ~dataset.transform
    col, row = inverse @ (np.asarray(east), np.asarray(north))
    col = np.asarray(col) - 0.5  # pixel centres at integers
    row = np.asarray(row) - 0.5
    finite = np.isfinite(col) & np.isfinite(row)
    h, w = dataset.height, dataset.width
    covered = finite & (col >= -0.5) & (col <= w - 0.5) & (row >= -0.5) & (row <= h - 0.5)
    if not covered.any():
        b = dataset.bounds
        raise DemError(
            f"DEM {path} does not overlap the area: its bounds ({b.left:.6g}, {b.bottom:.6g}, {b.right:.6g}, "
            f"{b.top:.6g}) in {_crs_name(crs)} miss the grid around "
            f"{anchor.latitude:.5f} N, {anchor.longitude:.5f} E"
        )

    # Window under the grid, one pixel of slack for the bilinear stencil.
    r_lo = max(int(math.floor(row[covered].min())) - 1, 0)
    r_hi = min(int(math.ceil(row[covered].max())) + 2, h)
    c_lo = max(int(math.floor(col[covered].min())) - 1, 0)
    c_hi = min(int(math.ceil(col[covered].max())) + 2, w)
    window = Window(c_lo, r_lo, c_hi - c_lo, r_hi - r_lo)
    step = _pixels_per_cell(row, col, covered)
    # The UTM scale factor makes 5 m cells 4.998 px of a 1 m DEM: allow a little slack.
    factor = max(int(math.floor(step + 0.1)), 1) if step >= 1.9 else 1
    out_h = max(int(math.ceil(window.height / factor)), 2 if window.height >= 2 else 1)
    out_w = max(int(math.ceil(window.width / factor)), 2 if window.width >= 2 else 1)
    try:
        data = dataset.read(1, window=window, out_shape=(out_h, out_w), masked=True,
                            resampling=Resampling.average if factor > 1 else Resampling.nearest)
    except rasterio.errors.RasterioError as exc:
        raise DemError(f"DEM {path}: reading failed ({exc})") from None
    values = np.ma.filled(data.astype(np.float64), np.nan)
    values[~np.isfinite(values)] = np.nan
    if not np.isfinite(values).any():
        raise DemError(f"DEM {path} is all nodata over the area")
    low, high = np.nanmin(values), np.nanmax(values)
    if low < PLAUSIBLE_ELEVATION[0] or high > PLAUSIBLE_ELEVATION[1]:
        raise DemError(
            f"DEM {path} has elevations {low:.6g} to {high:.6g} m, outside {PLAUSIBLE_ELEVATION}: "
            f"is the nodata value missing from the file, or are the units not metres?"
        )

    # Fractional coordinates in the (possibly averaged) window.
    sy = window.height / out_h
    sx = window.width / out_w
    wr = (row + 0.5 - r_lo) / sy - 0.5
    wc = (col + 0.5 - c_lo) / sx - 0.5
    z = np.full(grid.shape, np.nan)
    z[covered] = _bilinear_nan(values, wr[covered], wc[covered])

    missing = ~np.isfinite(z)
    n_required = int(required.sum()) or 1
    outside = int((~covered & required).sum())
    nodata = int((covered & missing & required).sum())
    fraction = (outside + nodata) / n_required
    if fraction > max_missing:
        raise DemError(
            f"DEM {path} lacks data for {100 * fraction:.1f} % of the flight area "
            f"({100 * outside / n_required:.1f} % outside the raster, {100 * nodata / n_required:.1f} % nodata); "
            f"at most {100 * max_missing:.1f} % can be filled by interpolation"
        )
    filled = int(missing.sum())
    if filled:
        if filled == missing.size:
            raise DemError(f"DEM {path} has no valid elevation on the working grid")
        z = fill_holes(z)
    pixel = grid.resolution / step if step > 0 else float("nan")
    info = DemInfo(str(path), _crs_name(crs), w, h, pixel, factor, fraction, filled)
    return z, info


def _crs_name(crs: CRS) -> str:
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg else crs.name


def _pixels_per_cell(row: np.ndarray, col: np.ndarray, covered: np.ndarray) -> float:
    """Median distance, in DEM pixels, between horizontally adjacent grid cells."""
    if row.shape[1] < 2:
        return 0.0
    both = covered[:, 1:] & covered[:, :-1]
    if not both.any():
        return 0.0
    d = np.hypot(np.diff(row, axis=1)[both], np.diff(col, axis=1)[both])
    return float(np.median(d))


def _bilinear_nan(values: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Bilinear interpolation on pixel centres (edges clamped); NaN neighbours give NaN."""
    h, w = values.shape
    row = np.clip(row, 0.0, h - 1.0)
    col = np.clip(col, 0.0, w - 1.0)
    r0 = np.minimum(np.floor(row).astype(int), max(h - 2, 0))
    c0 = np.minimum(np.floor(col).astype(int), max(w - 2, 0))
    r1 = np.minimum(r0 + 1, h - 1)
    c1 = np.minimum(c0 + 1, w - 1)
    fr = row - r0
    fc = col - c0
    # A neighbour with zero weight must not poison the result with its NaN.
    def term(v: np.ndarray, weight: np.ndarray) -> np.ndarray:
        return np.where(weight > 0, v * weight, 0.0)

    with np.errstate(invalid="ignore"):
        out = (term(values[r0, c0], (1 - fr) * (1 - fc)) + term(values[r0, c1], (1 - fr) * fc)
               + term(values[r1, c0], fr * (1 - fc)) + term(values[r1, c1], fr * fc))
    return out


def fill_holes(z: np.ndarray, band: int = FILL_BAND) -> np.ndarray:
    """Fill NaN cells by harmonic interpolation (discrete Laplace equation, 4-neighbours).

    Known cells are Dirichlet values; the grid edge is a natural (zero-flux) boundary, so
    regions that touch it are extended smoothly. Linear surfaces are reproduced exactly
    in holes narrower than ``2 * band`` cells. Cells farther than ``band`` cells from any
    data (a DEM ending inside the margin) first take the nearest value, which bounds the
    sparse solve to a band around the data.
    """
    from scipy import ndimage, sparse
    from scipy.sparse.linalg import spsolve

    z = np.array(z, dtype=float)
    unknown = ~np.isfinite(z)
    n = int(unknown.sum())
    if n == 0:
        return z
    if n == z.size:
        raise ValueError("cannot fill a grid without any valid value")
    distance, (near_r, near_c) = ndimage.distance_transform_edt(unknown, return_indices=True)
    far = distance > band
    if far.any():
        z[far] = z[near_r[far], near_c[far]]
        unknown &= ~far
        n = int(unknown.sum())
    index = np.full(z.shape, -1, dtype=np.int64)
    index[unknown] = np.arange(n)
    rows, cols = np.nonzero(unknown)
    diag = np.zeros(n)
    rhs = np.zeros(n)
    i_list, j_list = [], []
    h, w = z.shape
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        nr, nc = rows + dr, cols + dc
        inside = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
        src = np.nonzero(inside)[0]
        nr, nc = nr[inside], nc[inside]
        diag[src] += 1.0
        nb = index[nr, nc]
        is_unknown = nb >= 0
        i_list.append(src[is_unknown])
        j_list.append(nb[is_unknown])
        np.add.at(rhs, src[~is_unknown], z[nr[~is_unknown], nc[~is_unknown]])
    i_all = np.concatenate(i_list)
    j_all = np.concatenate(j_list)
    matrix = sparse.csr_matrix(
        (np.concatenate([diag, -np.ones(len(i_all))]), (np.concatenate([np.arange(n), i_all]),
                                                        np.concatenate([np.arange(n), j_all]))),
        shape=(n, n),
    )
    z[unknown] = spsolve(matrix, rhs)
    return z
