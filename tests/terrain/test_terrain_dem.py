"""GeoTIFF DEM loading: real files written with rasterio in geographic and UTM CRSs,
checked against the analytic surfaces they were written from; malformed DEMs refused."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from affine import Affine
from scipy.interpolate import RegularGridInterpolator

from sar_common.geodesy import GeoAnchor
from terrain_server.dem import DemError, fill_holes, load_geotiff, read_geotiff
from terrain_server.scenario import default_scenario_path, domain_mask, load_scenario, working_grid
from terrain_server.terrain import build_terrain

def from_origin(west: float, north: float, xsize: float, ysize: float) -> Affine:
    """North-up geotransform (rasterio's helper, without its deprecated operator)."""
    return Affine(xsize, 0.0, west, 0.0, -ysize, north)


LAT0, LON0 = 45.2368, 14.2031
ARCSEC = 1.0 / 3600.0


def hill(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """A Gaussian hill on a tilted plane, defined in lat/lon degrees [m]."""
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    gauss = np.exp(-(((lat - 45.232) / 0.006) ** 2 + ((lon - 14.205) / 0.009) ** 2) / 2.0)
    return 1000.0 + 300.0 * gauss + 2000.0 * (lat - LAT0) - 1500.0 * (lon - LON0)


def plane(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    return 900.0 + 4000.0 * (np.asarray(lat) - LAT0) + 2500.0 * (np.asarray(lon) - LON0)


def write_tif(path: Path, data: np.ndarray, crs: str | None, transform, nodata=None, driver="GTiff") -> Path:
    data = np.asarray(data)
    if data.ndim == 2:
        data = data[None]
    profile = dict(driver=driver, width=data.shape[2], height=data.shape[1], count=data.shape[0],
                   dtype=data.dtype, transform=transform)
    if crs is not None:
        profile["crs"] = crs
    if nodata is not None:
        profile["nodata"] = nodata
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(data)
    return path


def geographic_dem(path: Path, surface, west_px=80, north_px=30, width=160, height=120, holes=()) -> Path:
    """1 arc-second EPSG:4326 DEM like Copernicus GLO-30 around the home point."""
    west, north = LON0 - west_px * ARCSEC, LAT0 + north_px * ARCSEC
    lon = west + (np.arange(width) + 0.5) * ARCSEC
    lat = north - (np.arange(height) + 0.5) * ARCSEC
    lon2, lat2 = np.meshgrid(lon, lat)
    z = surface(lat2, lon2).astype(np.float32)
    for r, c, size in holes:
        z[r:r + size, c:c + size] = -9999.0
    return write_tif(path, z, "EPSG:4326", from_origin(west, north, ARCSEC, ARCSEC), nodata=-9999.0)


def utm_dem(path: Path, surface, pixel=10.0, west_m=1300.0, north_m=500.0, width=260, height=240,
            holes=()) -> Path:
    """EPSG:32633 (UTM 33N, central meridian 15 E) DEM; the surface is evaluated in lat/lon."""
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True)
    e0, n0 = to_utm.transform(LON0, LAT0)
    west, north = e0 - west_m, n0 + north_m
    east = west + (np.arange(width) + 0.5) * pixel
    northing = north - (np.arange(height) + 0.5) * pixel
    ee, nn = np.meshgrid(east, northing)
    lon, lat = to_utm.transform(ee, nn, direction="INVERSE")
    z = surface(lat, lon).astype(np.float32)
    for r, c, size in holes:
        z[r:r + size, c:c + size] = -9999.0
    return write_tif(path, z, "EPSG:32633", from_origin(west, north, pixel, pixel), nodata=-9999.0)


@pytest.fixture(scope="module")
def paper():
    scenario = load_scenario(default_scenario_path())
    grid = working_grid(scenario, 5.0, 150.0)
    x, y = grid.meshgrid()
    lat, lon, _ = scenario.anchor.to_geodetic(x, y)
    return scenario, grid, domain_mask(scenario, grid), lat, lon


def hole_cells(path: Path, anchor: GeoAnchor, grid) -> np.ndarray:
    """Grid cells whose bilinear stencil touches a nodata pixel of the file."""
    with rasterio.open(path) as ds:
        bad = ds.read(1, masked=True).mask
        x, y = grid.meshgrid()
        lat, lon, _ = anchor.to_geodetic(x, y)
        e, n = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True).transform(lon, lat)
        col, row = ~ds.transform @ (e, n)
    r = np.clip(np.floor(np.asarray(row) - 0.5).astype(int), 0, bad.shape[0] - 2)
    c = np.clip(np.floor(np.asarray(col) - 0.5).astype(int), 0, bad.shape[1] - 2)
    return bad[r, c] | bad[r + 1, c] | bad[r, c + 1] | bad[r + 1, c + 1]


def test_geographic_dem_matches_analytic_hill(tmp_path, paper):
    scenario, grid, domain, lat, lon = paper
    path = geographic_dem(tmp_path / "glo30.tif", hill, holes=[(40, 70, 3), (75, 100, 2)])
    z, info = read_geotiff(path, scenario.anchor, grid, required=domain)
    assert z.shape == grid.shape and np.isfinite(z).all()
    assert info.crs == "EPSG:4326" and info.filled_cells > 0
    err = np.abs(z - hill(lat, lon))
    holes = hole_cells(path, scenario.anchor, grid)
    assert holes.sum() > 100  # the holes do reach the grid
    # Bilinear on 1" pixels of a 300 m hill: well under 0.2 m; filled holes within 1.5 m.
    assert err[~holes].max() < 0.2, err[~holes].max()
    assert err[holes].max() < 1.5, err[holes].max()


def test_utm_dem_matches_analytic_hill(tmp_path, paper):
    scenario, grid, domain, lat, lon = paper
    path = utm_dem(tmp_path / "utm.tif", hill, holes=[(100, 120, 4)])
    z = load_geotiff(path, scenario.anchor, grid, required=domain)
    err = np.abs(z - hill(lat, lon))
    holes = hole_cells(path, scenario.anchor, grid)
    assert holes.any()
    # UTM north is 0.57 deg off true north here and the scale is not 1: ignoring either
    # would put errors of metres on this slope.
    assert err[~holes].max() < 0.1, err[~holes].max()
    assert err[holes].max() < 1.5, err[holes].max()


def test_plane_with_holes_is_reproduced_exactly(tmp_path, paper):
    scenario, grid, domain, lat, lon = paper
    path = utm_dem(tmp_path / "plane.tif", plane, holes=[(60, 60, 5), (150, 180, 3)])
    z = load_geotiff(path, scenario.anchor, grid, required=domain)
    # Harmonic filling reproduces (near-)linear ground; only float32 storage limits it.
    assert np.abs(z - plane(lat, lon)).max() < 0.01


def test_fine_dem_is_averaged_not_aliased(tmp_path):
    scenario = square_scenario(tmp_path, LAT0, LON0, half=120.0)
    grid = working_grid(scenario, 5.0, 30.0)
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True)
    e0, n0 = to_utm.transform(LON0, LAT0)
    size = 560
    west, north = e0 - size / 2, n0 + size / 2
    ee, nn = np.meshgrid(west + np.arange(size) + 0.5, north - np.arange(size) - 0.5)
    lon, lat = to_utm.transform(ee, nn, direction="INVERSE")
    checker = 10.0 * (1 - 2 * ((np.arange(size)[:, None] + np.arange(size)[None, :]) % 2))
    data = (plane(lat, lon) + checker).astype(np.float32)
    path = write_tif(tmp_path / "fine.tif", data, "EPSG:32633", from_origin(west, north, 1.0, 1.0))
    z, info = read_geotiff(path, scenario.anchor, grid)
    assert info.decimation == 5
    x, y = grid.meshgrid()
    la, lo, _ = scenario.anchor.to_geodetic(x, y)
    # Point sampling would see the +-10 m checkerboard; 5 x 5 averages leave < 1 m.
    assert np.abs(z - plane(la, lo)).max() < 1.0


def test_fill_holes_is_harmonic():
    rows, cols = np.mgrid[0:30, 0:40]
    z = 3.0 * rows - 2.0 * cols + 7.0
    holey = z.copy()
    holey[5:12, 8:20] = np.nan
    holey[0:4, 0:5] = np.nan  # touches the edge: extended with zero flux there, so only finite
    filled = fill_holes(holey)
    assert np.abs(filled[5:12, 8:20] - z[5:12, 8:20]).max() < 1e-9
    assert np.isfinite(filled).all()
    with pytest.raises(ValueError):
        fill_holes(np.full((3, 3), np.nan))
    # Far from any data (a DEM ending in the margin) cells take the nearest value.
    wide = np.full((20, 200), np.nan)
    wide[:, :10] = z[:20, :10]
    far = fill_holes(wide, band=5)
    assert np.isfinite(far).all()
    np.testing.assert_array_equal(far[:, 150], wide[:, 9])


def square_scenario(tmp_path: Path, lat: float, lon: float, half: float = 300.0, name: str = "square",
                    offset: float = 75.0) -> "object":
    """A one-zone scenario: an ENU square of side 2*half around the home point, offset flight area."""
    anchor = GeoAnchor(lat, lon, 0.0)
    sq = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) + [half / 3, -half / 4]
    la, lo, _ = anchor.to_geodetic(sq[:, 0], sq[:, 1], np.zeros(4))
    ring = [[float(a), float(b)] for a, b in zip(lo, la)]
    data = {
        "type": "FeatureCollection",
        "properties": {"name": name, "home": [lon, lat], "flight_area_offset": offset, "max_altitude": 300.0},
        "features": [{"type": "Feature", "properties": {"role": "zone", "name": "Z", "people": 10},
                      "geometry": {"type": "Polygon", "coordinates": [ring + [ring[0]]]}}],
    }
    path = tmp_path / f"{name}.geojson"
    path.write_text(json.dumps(data))
    return load_scenario(path)


def test_jacksboro_real_dem_with_real_georeferencing(tmp_path):
    """matplotlib's real DEM (3" WGS84, Jacksboro fault, TN) as a GeoTIFF, loaded through the server path."""
    from matplotlib import cbook

    dem = cbook.get_sample_data("jacksboro_fault_dem.npz")
    elevation = np.asarray(dem["elevation"], dtype=np.int16)
    dx, dy = float(dem["dx"]), float(dem["dy"])
    west = float(dem["xmin"])
    north = max(float(dem["ymin"]), float(dem["ymax"]))  # the file's labels are swapped; row 0 is north
    path = write_tif(tmp_path / "jacksboro.tif", elevation, "EPSG:4326", from_origin(west, north, dx, dy))
    height, width = elevation.shape
    lat_c, lon_c = north - dy * height / 2, west + dx * width / 2
    scenario = square_scenario(tmp_path, lat_c, lon_c, half=1500.0, name="jacksboro")
    terrain = build_terrain(scenario, str(path), resolution=30.0)

    # Independent reference: linear interpolation of the raw array in lat/lon.
    lats = north - (np.arange(height) + 0.5) * dy
    lons = west + (np.arange(width) + 0.5) * dx
    ref = RegularGridInterpolator((lats[::-1], lons), elevation[::-1].astype(float))
    x, y = terrain.grid.meshgrid()
    la, lo, _ = terrain.anchor.to_geodetic(x, y)
    expected = ref(np.column_stack([la.ravel(), lo.ravel()])).reshape(x.shape)
    assert np.abs(terrain.amsl - expected).max() < 1e-3
    assert terrain.anchor.altitude == pytest.approx(float(ref([[lat_c, lon_c]])[0]), abs=0.5)
    assert terrain.height_at(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert 236 <= terrain.amsl.min() and terrain.amsl.max() <= 1076
    assert terrain.relief() > 100.0  # real Appalachian relief over a 3 km square


# ---------------------------------------------------------------------------- refusals


def test_not_a_geotiff(tmp_path, paper):
    scenario, grid, *_ = paper
    bogus = tmp_path / "dem.tif"
    bogus.write_text("this is not a raster\n")
    with pytest.raises(DemError, match="not a readable GeoTIFF"):
        load_geotiff(bogus, scenario.anchor, grid)
    png = write_tif(tmp_path / "dem.png", np.zeros((20, 20), np.uint8), "EPSG:4326",
                    from_origin(LON0, LAT0, ARCSEC, ARCSEC), driver="PNG")
    with pytest.raises(DemError, match="PNG raster, not a GeoTIFF"):
        load_geotiff(png, scenario.anchor, grid)
    with pytest.raises(DemError, match="does not exist"):
        load_geotiff(tmp_path / "missing.tif", scenario.anchor, grid)


def test_no_crs(tmp_path, paper):
    scenario, grid, *_ = paper
    path = write_tif(tmp_path / "nocrs.tif", np.ones((50, 50), np.float32), None,
                     from_origin(LON0 - 0.01, LAT0 + 0.01, ARCSEC, ARCSEC))
    with pytest.raises(DemError, match="no CRS"):
        load_geotiff(path, scenario.anchor, grid)


def test_wrong_band_count(tmp_path, paper):
    scenario, grid, *_ = paper
    path = write_tif(tmp_path / "rgb.tif", np.ones((3, 50, 50), np.uint8), "EPSG:4326",
                     from_origin(LON0 - 0.01, LAT0 + 0.01, ARCSEC, ARCSEC))
    with pytest.raises(DemError, match="3 bands"):
        load_geotiff(path, scenario.anchor, grid)


def test_no_overlap(tmp_path, paper):
    scenario, grid, *_ = paper
    path = write_tif(tmp_path / "far.tif", np.full((60, 60), 500.0, np.float32), "EPSG:4326",
                     from_origin(16.5, 43.5, ARCSEC, ARCSEC))
    with pytest.raises(DemError, match="does not overlap"):
        load_geotiff(path, scenario.anchor, grid)


def test_all_nodata(tmp_path, paper):
    scenario, grid, *_ = paper
    path = geographic_dem(tmp_path / "empty.tif", lambda la, lo: np.full(np.shape(la), -9999.0))
    with pytest.raises(DemError, match="all nodata"):
        load_geotiff(path, scenario.anchor, grid)


def test_too_much_nodata_in_flight_area(tmp_path, paper):
    scenario, grid, domain, *_ = paper
    path = geographic_dem(tmp_path / "holey.tif", hill, holes=[(45, 45, 40)])
    with pytest.raises(DemError, match=r"lacks data for .* nodata"):
        load_geotiff(path, scenario.anchor, grid, required=domain)
    # The same file passes when that much may be missing.
    z = load_geotiff(path, scenario.anchor, grid, required=domain, max_missing_fraction=0.9)
    assert np.isfinite(z).all()


def test_dem_not_covering_flight_area(tmp_path, paper):
    scenario, grid, domain, *_ = paper
    path = geographic_dem(tmp_path / "half.tif", hill, west_px=0)  # starts at the home meridian
    with pytest.raises(DemError, match="outside the raster"):
        load_geotiff(path, scenario.anchor, grid, required=domain)
    with pytest.raises(DemError, match="outside the raster"):
        build_terrain(scenario, str(path), 5.0)


def test_untagged_nodata_is_refused(tmp_path, paper):
    scenario, grid, *_ = paper
    z = np.full((120, 160), 800.0, np.float32)
    z[50:60, 70:80] = -32768.0  # nodata without a nodata tag
    west, north = LON0 - 80 * ARCSEC, LAT0 + 30 * ARCSEC
    path = write_tif(tmp_path / "untagged.tif", z, "EPSG:4326", from_origin(west, north, ARCSEC, ARCSEC))
    with pytest.raises(DemError, match="nodata value missing"):
        load_geotiff(path, scenario.anchor, grid)


def test_build_terrain_from_dem_anchors_home_at_zero(tmp_path, paper):
    scenario, grid, domain, lat, lon = paper
    path = utm_dem(tmp_path / "utm.tif", hill)
    terrain = build_terrain(scenario, str(path), 5.0)
    assert terrain.height_at(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert terrain.anchor.altitude == pytest.approx(float(hill(LAT0, LON0)), abs=0.1)
    assert np.abs(terrain.amsl - hill(lat, lon)).max() < 0.1
    assert "EPSG:32633" in terrain.source
