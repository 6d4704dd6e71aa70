"""Georeferencing: ground point -> pixel -> ray -> DEM lands within one GSD; camera convention."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coverage_tracker.sensing import in_fov, nadir_optical_rotation
from sar_common.geodesy import PAPER_HOME
from sar_common.grid import GridSpec
from sar_common.presets import camera_spec
from coverage_tracker.camera_geometry import (
    enu_to_geodetic, intersect_dem, nadir_gsd_cm, pixel_rays, pixels_to_ground, project_points,
)

GRID = GridSpec(-300.0, -300.0, 5.0, 120, 120)
X, Y = GRID.meshgrid()
TERRAINS = {
    "flat": np.full(GRID.shape, 12.0),
    "sloped": 0.35 * X - 0.2 * Y + 3.0,                                  # about 22 deg
    "bumpy": 0.15 * X + 6.0 * np.sin(X / 37.0) * np.cos(Y / 23.0),       # curved surface
}


@pytest.mark.parametrize("terrain", sorted(TERRAINS))
@pytest.mark.parametrize("preset", ["zenmuse_x5s", "mavic_2_enterprise_dual", "zenmuse_z30"])
def test_round_trip_within_one_gsd(terrain, preset):
    z = TERRAINS[terrain]
    spec = camera_spec(preset)
    rng = np.random.default_rng(hash((terrain, preset)) % 2**32)
    for yaw in (0.0, 1.1, -2.5):
        rot = nadir_optical_rotation(yaw) @ Rotation.from_euler("xy", rng.uniform(-0.1, 0.1, 2)).as_matrix()
        cam = np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), 0.0])
        ground_below = float(GRID.sample_bilinear(z, cam[0], cam[1]))
        cam[2] = ground_below + 80.0
        # Ground points spread over the footprint (pixel -> ground defines them exactly).
        u = rng.uniform(0, spec.image_width, 50)
        v = rng.uniform(0, spec.image_height, 50)
        pts, ok = pixels_to_ground(u, v, spec, cam, rot, GRID, z)
        assert ok.all()
        # They lie on the DEM ...
        np.testing.assert_allclose(pts[:, 2], GRID.sample_bilinear(z, pts[:, 0], pts[:, 1]), atol=1e-3)
        # ... and project back to the same pixels.
        pu, pv, depth = project_points(pts, cam, rot, spec)
        np.testing.assert_allclose(pu, u, atol=1e-3)
        np.testing.assert_allclose(pv, v, atol=1e-3)
        # A known ground point -> its pixel -> back to ground: within one GSD (at its range).
        for px, py in rng.uniform(-15, 15, (10, 2)) + cam[:2]:
            p = np.array([px, py, float(GRID.sample_bilinear(z, px, py))])
            uu, vv, _ = project_points(p[None], cam, rot, spec)
            back, ok1 = pixels_to_ground(uu, vv, spec, cam, rot, GRID, z)
            assert ok1[0]
            gsd_m = nadir_gsd_cm(spec, float(np.linalg.norm(p - cam))) / 100.0
            assert np.linalg.norm(back[0] - p) <= gsd_m, (terrain, preset, yaw)
            # Quantised to the pixel centre (what a detector box gives), still within one GSD.
            back_q, _ = pixels_to_ground(np.floor(uu) + 0.5, np.floor(vv) + 0.5, spec, cam, rot, GRID, z)
            assert np.linalg.norm(back_q[0, :2] - p[:2]) <= gsd_m * 1.5 / math.cos(math.atan(0.41))


def test_image_orientation_matches_sensing_convention():
    spec = camera_spec("zenmuse_x5s")
    yaw = 0.7
    rot = nadir_optical_rotation(yaw)
    cam = np.array([0.0, 0.0, 100.0])
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    starboard = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    ahead = cam + 20 * heading - [0, 0, 100]
    right = cam + 20 * starboard - [0, 0, 100]
    u, v, _ = project_points(np.array([ahead, right]), cam, rot, spec)
    assert v[0] < spec.image_height / 2 and abs(u[0] - spec.image_width / 2) < 1e-6  # top = heading
    assert u[1] > spec.image_width / 2 and abs(v[1] - spec.image_height / 2) < 1e-6  # right = starboard
    # The image edges are the FOV pyramid of the coverage model.
    pts = np.random.default_rng(0).uniform([-80, -80, -100], [80, 80, -100], (2000, 3))
    pu, pv, _ = project_points(pts + cam, cam, rot, spec)
    inside_img = (pu >= 0) & (pu <= spec.image_width) & (pv >= 0) & (pv <= spec.image_height)
    np.testing.assert_array_equal(inside_img, in_fov(pts, rot, spec))
    # Nadir GSD is eqs. (7)-(8)
    assert nadir_gsd_cm(spec, 100.0) == pytest.approx(max(spec.gsd_cm(100.0)))


def test_first_intersection_and_invalid_rays():
    # A wall between the camera and the far ground: the ray stops at the wall.
    # The ray would reach the far ground at x = 100; the 90 m wall (cells beyond x = 20,
    # a bilinear ramp from x = 17.5 to 22.5) stops it at x = 21.84.
    z = np.where(X > 20.0, 90.0, 0.0)
    d = np.array([[1.0, 0.0, -1.0]]) / math.sqrt(2)
    pts, ok = intersect_dem(GRID, z, [0.0, 0.0, 100.0], d)
    assert ok[0] and pts[0, 0] == pytest.approx(415.0 / 19.0, abs=0.01)
    assert pts[0, 2] == pytest.approx(100.0 - 415.0 / 19.0, abs=0.01)
    # Upward rays, rays leaving the grid and NaN terrain are invalid (never guessed).
    dirs = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, -0.001], [0.0, 0.0, -1.0]])
    znan = np.zeros(GRID.shape)
    znan[55:65, 55:65] = np.nan
    pts, ok = intersect_dem(GRID, znan, [2.5, 2.5, 50.0], dirs)
    assert not ok.any() and np.isnan(pts).all()
    with pytest.raises(ValueError):
        intersect_dem(GRID, znan, [np.nan, 0, 0], dirs)


def test_geodetic_round_trip():
    p = np.array([[120.0, -45.0, 7.0]])
    lla = enu_to_geodetic(PAPER_HOME, p)
    back = np.array(PAPER_HOME.to_enu(lla[:, 0], lla[:, 1], lla[:, 2])).T
    np.testing.assert_allclose(back, p, atol=1e-6)
    assert lla[0, 0] < PAPER_HOME.latitude and lla[0, 1] > PAPER_HOME.longitude


def test_pixel_rays_are_unit_and_centre_is_axis():
    spec = camera_spec("zenmuse_z30")
    rot = nadir_optical_rotation(0.3)
    d = pixel_rays([spec.image_width / 2, 0.0], [spec.image_height / 2, 0.0], spec, rot)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[0], [0, 0, -1], atol=1e-12)
