"""Simulated camera: GSD/perspective, terrain occlusion as in the coverage model, people ground truth."""
import math

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from coverage_tracker.sensing import in_fov, line_of_sight, nadir_optical_rotation
from sar_common.grid import GridSpec
from sar_common.presets import camera_spec
from sim_uav.camera_render import (
    MIN_VISIBLE_FRACTION, Person, people_positions, render_image, scaled_spec, scenario_people,
)
from coverage_tracker.camera_geometry import project_points

GRID = GridSpec(-60.0, -60.0, 1.0, 120, 120)
X, Y = GRID.meshgrid()


def _person(x, y, **kw):
    return Person(x=x, y=y, heading=0.3, pose="standing", clothing=0, trousers=3, hair=0, **kw)


def test_size_gsd_and_determinism():
    spec = camera_spec("zenmuse_z30")
    z = np.zeros(GRID.shape)
    people = [_person(0.0, 0.0), _person(3.0, -2.0)]
    r1 = render_image(GRID, z, (0, 0, 15.0), spec, yaw=0.4, people=people, downscale=4, seed=3)
    r2 = render_image(GRID, z, (0, 0, 15.0), spec, yaw=0.4, people=people, downscale=4, seed=3)
    assert r1.image.shape == (270, 480, 3) and r1.image.dtype == np.uint8
    assert r1.spec == scaled_spec(spec, 4)
    np.testing.assert_array_equal(r1.image, r2.image)
    # Perspective/GSD: a standing person (0.48 m shoulders, 0.26 m deep) at 30 m spans
    # about 0.48 m / GSD pixels; GSD = eqs. (7)-(8) at 15 m for the 480 px image.
    gsd_m = max(r1.spec.gsd_cm(15.0)) / 100.0
    v = r1.people[0]
    assert v.labelled and v.in_fov and v.line_of_sight and v.visible_fraction == pytest.approx(1.0)
    x0, y0, x1, y1 = v.box
    diag = math.hypot(x1 - x0, y1 - y0)
    assert 0.4 / gsd_m <= diag <= 0.8 / gsd_m, (diag, gsd_m)
    # The box is around the projected ground position.
    u, vv, _ = project_points(np.array([[0.0, 0.0, 0.0]]), (0, 0, 15.0), nadir_optical_rotation(0.4), r1.spec)
    assert x0 - 2 <= u[0] <= x1 + 2 and y0 - 2 <= vv[0] <= y1 + 2
    # The person's pixels differ from the same scene without people.
    r0 = render_image(GRID, z, (0, 0, 15.0), spec, yaw=0.4, people=[], downscale=4, seed=3)
    diff = np.abs(r1.image.astype(int) - r0.image.astype(int)).sum(axis=2)
    assert diff[int(y0):int(y1), int(x0):int(x1)].mean() > 30
    # Coarser GSD -> smaller box.
    r_high = render_image(GRID, z, (0, 0, 30.0), spec, yaw=0.4, people=people[:1], downscale=4, seed=3)
    b = r_high.people[0].box
    assert math.hypot(b[2] - b[0], b[3] - b[1]) < 0.7 * diag


def test_terrain_occlusion_matches_coverage_model():
    # A 20 m wall east of x = 10 hides a person at x = 14 from a camera 50 m above x = -15
    # (heading north: the image width spans east-west, 36 m either side).
    z = np.where((X > 10.0) & (X < 12.0), 20.0, 0.0)
    spec = camera_spec("mavic_2_enterprise_dual")
    cam = np.array([-15.0, 0.0, 50.0])
    people = [_person(14.0, 0.0), _person(-15.0, 3.0)]
    r = render_image(GRID, z, cam, spec, yaw=math.pi / 2, people=people, downscale=8, seed=1)
    hidden, open_ = r.people
    rot = nadir_optical_rotation(math.pi / 2)
    pts = np.array([hidden.position, open_.position])
    np.testing.assert_array_equal(in_fov(pts - cam, rot, r.spec), [True, True])
    np.testing.assert_array_equal(line_of_sight(GRID, z, pts, cam), [hidden.line_of_sight, open_.line_of_sight])
    assert hidden.in_fov and not hidden.line_of_sight and not hidden.labelled and hidden.box is None
    assert open_.line_of_sight and open_.labelled
    # Pixels looking at the hidden person's place see the wall instead.
    u, v, _ = project_points(pts[:1], cam, rot, r.spec)
    g = r.ground[int(v[0]), int(u[0])]
    assert g[0] < 12.5 and g[2] > 1.0


def test_vegetation_hides_some_people():
    # Many people on random ground: some partly under canopy, visibility fraction is in [0, 1]
    # and labels follow the visible fraction.
    rng = np.random.default_rng(5)
    people = [Person(x=float(x), y=float(y), heading=0.0) for x, y in rng.uniform(-12, 12, (40, 2))]
    r = render_image(GRID, np.zeros(GRID.shape), (0, 0, 35.0), camera_spec("zenmuse_x5s"), people=people,
                     downscale=10, seed=11)
    fr = np.array([p.visible_fraction for p in r.people if p.in_fov])
    assert np.all((fr >= 0) & (fr <= 1))
    assert (fr < 0.99).any() and (fr > 0.99).any()
    for p in r.people:
        assert p.labelled == (p.box is not None and p.visible_fraction >= MIN_VISIBLE_FRACTION)


def test_scenario_people_follow_table5():
    from terrain_server.scenario import default_scenario_path, load_scenario

    sc = load_scenario(default_scenario_path())
    people = scenario_people(sc, seed=2)
    assert len(people) == 78 + 2
    counts = {z.name: sum(p.zone == z.name for p in people) for z in sc.zones}
    expected = {z.name: z.people for z in sc.zones}
    assert sum(counts.values()) == 78
    for name in counts:
        assert abs(counts[name] - 78 * expected[name] / sum(expected.values())) < 1.0
    for p in people:
        if p.zone in counts:
            assert Polygon(sc.zone(p.zone).polygon).contains(Point(p.x, p.y))
    ops = [p for p in people if p.zone == "home"]
    assert len(ops) == 2 and all(math.hypot(p.x, p.y) < 3 for p in ops)
    # Walking is slow and bounded.
    p0, p1 = people_positions(people, 0.0), people_positions(people, 10.0)
    assert np.max(np.linalg.norm(p1 - p0, axis=1)) < 10 * 0.5
    far = np.max([np.linalg.norm(people_positions(people, t) - p0, axis=1).max() for t in range(0, 3600, 60)])
    assert far <= 2 * 15.0 + 1e-9


def test_bad_inputs():
    spec = camera_spec("zenmuse_z30")
    with pytest.raises(ValueError):
        render_image(GRID, np.zeros(GRID.shape), (0, np.nan, 30), spec, downscale=8)
    with pytest.raises(ValueError):
        render_image(GRID, np.zeros(GRID.shape), (0, 0, 30), spec, downscale=0.5)


def test_ground_points_match_exact_ray_casting():
    # Interpolated ranges refined on each ray: the same valid pixels and ground points as
    # casting every pixel exactly, also behind a wall (occlusion edges are cast exactly).
    from coverage_tracker.camera_geometry import intersect_dem, pixel_rays
    from sim_uav.camera_render import RAY_TOLERANCE, ground_points

    hills = 6 * np.sin(X / 9.0) * np.cos(Y / 7.0)
    wall = np.where((X > 10.0) & (X < 12.0), 20.0, 0.0) + hills
    spec = scaled_spec(camera_spec("mavic_2_enterprise_dual"), 16)
    for z, cam, yaw in ((hills, (3.0, -4.0, 40.0), 0.7), (wall, (-15.0, 0.0, 50.0), math.pi / 2)):
        rot = nadir_optical_rotation(yaw)
        got, ok = ground_points(GRID, z, np.array(cam), rot, spec, (float(z.min()), float(z.max())))
        uu, vv = np.meshgrid(np.arange(spec.image_width) + 0.5, np.arange(spec.image_height) + 0.5)
        exact, ok_exact = intersect_dem(GRID, z, np.array(cam), pixel_rays(uu.ravel(), vv.ravel(), spec, rot))
        np.testing.assert_array_equal(ok, ok_exact.reshape(ok.shape))
        assert ok.mean() > 0.5
        err = np.linalg.norm(got - exact.reshape(got.shape), axis=2)[ok]
        assert err.max() < 0.1, err.max()
        height_gap = got[..., 2][ok] - GRID.sample_bilinear(z, got[..., 0][ok], got[..., 1][ok])
        assert np.abs(height_gap).max() <= RAY_TOLERANCE + 1e-9
