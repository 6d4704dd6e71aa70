"""Camera model: GSD (eqs. 7-8), FOV pyramid (eq. 1), footprint, occlusion, detection probability."""
import math

import numpy as np
import pytest

from sar_common.grid import GridSpec
from sar_common.presets import camera_spec

from coverage_tracker import sensing
from coverage_tracker.recall import RecallTable, paper_table_path

TABLE = RecallTable.load(paper_table_path())
X5S = camera_spec("zenmuse_x5s")


def _eq7(fov_deg, px, h):
    return 100.0 * 2.0 * h * math.tan(math.radians(fov_deg) / 2.0) / px


@pytest.mark.parametrize(
    "name, hfov, vfov, w, h",
    [
        ("zenmuse_x5s", 64.7, 39.2, 5280, 2970),
        ("zenmuse_z30", 56.9, 33.9, 1920, 1080),
        ("mavic_2_enterprise_dual", 72.5, 57.58, 4056, 3040),
    ],
)
@pytest.mark.parametrize("height", [35.0, 55.0, 75.0])
def test_coverage_gsd_paper_cameras(name, hfov, vfov, w, h, height):
    spec = camera_spec(name)
    expected = max(_eq7(hfov, w, height), _eq7(vfov, h, height))
    assert sensing.gsd_cm(spec, height) == pytest.approx(expected, rel=1e-12)
    # eqs. 7 and 8 agree for these cameras (the paper says the two GSDs are the same)
    assert _eq7(hfov, w, height) == pytest.approx(_eq7(vfov, h, height), rel=2e-3)


def test_coverage_gsd_x5s_55m_value():
    # 2 * 55 * tan(32.35 deg) / 5280 * 100 = 1.3196 cm/px
    assert sensing.gsd_cm(X5S, 55.0) == pytest.approx(1.32, abs=0.005)
    np.testing.assert_allclose(sensing.gsd_cm(X5S, np.array([35.0, 70.0])), [0.8397, 1.6795], atol=1e-3)


def test_coverage_nadir_footprint_formula():
    w, h = sensing.nadir_footprint(X5S, 55.0)
    assert w == pytest.approx(2 * 55 * math.tan(math.radians(64.7 / 2)))
    assert h == pytest.approx(2 * 55 * math.tan(math.radians(39.2 / 2)))
    with pytest.raises(ValueError):
        sensing.nadir_footprint(X5S, float("nan"))


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2])
def test_coverage_flat_footprint_matches_fov(yaw):
    res = 0.25
    grid = GridSpec(-60.0 + 0.1, -60.0 + 0.07, res, 480, 480)  # offsets: no cell centre on the FOV edges
    elevation = np.full(grid.shape, 12.0)
    height = 55.0
    s = sensing.sense(grid, elevation, (0.0, 0.0, 12.0 + height), yaw, X5S, TABLE)
    x, y = grid.meshgrid()
    x, y = x[s.rows, s.cols][s.seen], y[s.rows, s.cols][s.seen]
    across, along = sensing.nadir_footprint(X5S, height)
    # width (horizontal_fov) across track: for yaw 0 (east) across track is y, for yaw 90 deg it is x.
    ext_across, ext_along = (np.ptp(y), np.ptp(x)) if yaw == 0.0 else (np.ptp(x), np.ptp(y))
    assert ext_across == pytest.approx(across, abs=res)
    assert ext_along == pytest.approx(along, abs=res)
    assert s.footprint_area(grid) == pytest.approx(across * along, rel=0.02)
    assert np.all(s.p[s.seen] > 0)  # the whole nadir footprint is within the recall table at 55 m


def _hand_p(grid, height, yaw, spec, table):
    """Eq. (1) on flat ground at z=0, written out without the module's helpers."""
    x, y = grid.meshgrid()
    along = x * math.cos(yaw) + y * math.sin(yaw)
    across = x * math.sin(yaw) - y * math.cos(yaw)
    inside = (np.abs(across) <= height * math.tan(spec.horizontal_fov / 2)) & (
        np.abs(along) <= height * math.tan(spec.vertical_fov / 2)
    )
    rng = np.sqrt(x**2 + y**2 + height**2)
    g = np.maximum(
        100 * 2 * rng * math.tan(spec.horizontal_fov / 2) / spec.image_width,
        100 * 2 * rng * math.tan(spec.vertical_fov / 2) / spec.image_height,
    )
    p = np.zeros(grid.shape)
    for i, j in zip(*np.nonzero(inside)):
        gij = g[i, j]
        value = 0.0
        if gij < table.gsd_min_cm[0]:
            value = table.recall[0]
        for lo, hi, r in zip(table.gsd_min_cm, table.gsd_max_cm, table.recall):
            if lo <= gij < hi or (hi == table.gsd_max_cm[-1] and gij == hi):
                value = r
        p[i, j] = value
    margin = np.minimum(
        np.abs(np.abs(across) - height * math.tan(spec.horizontal_fov / 2)),
        np.abs(np.abs(along) - height * math.tan(spec.vertical_fov / 2)),
    )
    return p, margin


def _full(grid, rows, cols, window):
    out = np.zeros(grid.shape)
    out[rows, cols] = window
    return out


@pytest.mark.parametrize("name, height", [("zenmuse_x5s", 55.0), ("zenmuse_z30", 75.0), ("mavic_2_enterprise_dual", 35.0)])
def test_coverage_detection_probability_flat_matches_hand_formula(name, height):
    spec = camera_spec(name)
    grid = GridSpec(-150.0, -150.0, 1.0, 300, 300)
    yaw = math.radians(30.0)
    rows, cols, pw = sensing.detection_probability(grid, np.zeros(grid.shape), (0, 0, height), yaw, spec, TABLE)
    p = _full(grid, rows, cols, pw)
    hand, margin = _hand_p(grid, height, yaw, spec, TABLE)
    safe = margin > 1e-6
    assert np.count_nonzero(hand) > 500
    np.testing.assert_allclose(p[safe], hand[safe], atol=0.0, rtol=0.0)


def test_coverage_detection_probability_with_quaternion_equals_yaw():
    grid = GridSpec(-100.0, -100.0, 2.0, 100, 100)
    rng = np.random.default_rng(3)
    elev = rng.normal(0, 3, grid.shape)
    yaw = 1.1
    a = sensing.detection_probability(grid, elev, (5, -3, 60), yaw, X5S, TABLE)
    b = sensing.detection_probability(
        grid, elev, (5, -3, 60), 0.0, X5S, TABLE, orientation=sensing.nadir_optical_quaternion(yaw)
    )
    assert a[0] == b[0] and a[1] == b[1]
    np.testing.assert_array_equal(a[2], b[2])


def test_coverage_nadir_optical_frame_convention():
    yaw = math.radians(30)
    rot = sensing.nadir_optical_rotation(yaw)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1])                                      # looks down
    np.testing.assert_allclose(rot[:, 1], [-math.cos(yaw), -math.sin(yaw), 0], atol=1e-15)  # image down = aft
    np.testing.assert_allclose(rot[:, 0], [math.sin(yaw), -math.cos(yaw), 0], atol=1e-15)   # image right = starboard
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(sensing.rotation_from_quaternion(sensing.nadir_optical_quaternion(yaw)), rot, atol=1e-12)
    with pytest.raises(ValueError):
        sensing.rotation_from_quaternion([0, 0, 0, 0])


def test_coverage_point_behind_ridge_is_hidden():
    grid = GridSpec(-100.0, -50.0, 1.0, 200, 100)
    x, _ = grid.meshgrid()
    # A 30 m high, ~4 m thick wall along y at x = 15; flat ground elsewhere.
    elev = np.where(np.abs(x - 15.0) <= 2.0, 30.0, 0.0)
    cam = (0.0, 0.0, 60.0)
    yaw = math.pi / 2  # heading north: the image width (64.7 deg) spans x
    s = sensing.sense(grid, elev, cam, yaw, X5S, TABLE)
    no_occ = sensing.sense(grid, elev, cam, yaw, X5S, TABLE, occlusion=False)

    def p_at(result, px, py):
        r, c = grid.cell_index(px, py)
        return result.p[r - result.rows.start, c - result.cols.start]

    behind, in_front, between = (25.5, 0.5), (-20.5, 0.5), (8.5, 0.5)
    assert p_at(no_occ, *behind) > 0.5            # inside the FOV pyramid ...
    assert p_at(s, *behind) == 0.0                # ... but hidden by the ridge
    assert p_at(s, *in_front) > 0.5
    assert p_at(s, *between) > 0.5
    assert p_at(s, 15.5, 0.5) > 0.5               # the ridge top itself is seen
    # The shadow on the ground: the sight line from ground point x to the camera clears the
    # wall's top edge (x = 17, z = 30) only if 60 (1 - 17 / x) > 30, i.e. x > 34; the FOV ends
    # at 60 tan(32.35 deg) = 38 m.
    xs = grid.x_centers()[s.cols]
    row = grid.cell_index(0.0, 0.5)[0] - s.rows.start
    shadow = (xs >= 18.5) & (xs <= 31.5)
    lit = (xs >= 35.5) & (xs <= 37.5)
    assert not np.any(s.seen[row, shadow])
    assert np.all(no_occ.seen[row, shadow])
    assert np.all(s.seen[row, lit])


def test_coverage_line_of_sight_slope_facing_away():
    # A plane rising away from the camera at 30 deg is self-visible; one falling away at 60 deg
    # (steeper than the sight line) hides the points below its crest.
    grid = GridSpec(-50.0, -50.0, 0.5, 200, 200)
    x, _ = grid.meshgrid()
    up = np.maximum(x - 10.0, 0.0) * math.tan(math.radians(30))
    cam = np.array([-30.0, 0.0, 40.0])
    pts = np.array([[20.0, 0.0, 10.0 * math.tan(math.radians(30))]])
    assert sensing.line_of_sight(grid, up, pts, cam)[0]
    crest = np.where(x < 10.0, 20.0, 20.0 - (x - 10.0) * math.tan(math.radians(60)))
    crest = np.maximum(crest, 0.0)
    pt_low = np.array([[14.0, 0.0, 20.0 - 4.0 * math.tan(math.radians(60))]])
    # sight line to (-30, 40): at x = 10 it is at 13.07 + 40 * 26.93 / 44 = 15.5 m < 20 m
    assert not sensing.line_of_sight(grid, crest, pt_low, cam)[0]
    assert sensing.line_of_sight(grid, crest, pt_low, np.array([0.0, 0.0, 40.0]))[0]  # steeper line clears it


def test_coverage_footprint_window_contains_all_seen_cells():
    # The bounding window must not cut the footprint: compare with brute force over the whole grid.
    grid = GridSpec(-200.0, -200.0, 2.0, 200, 200)
    x, y = grid.meshgrid()
    elev = 30 * np.sin(x / 37.0) * np.cos(y / 23.0) - 0.002 * (x**2)
    cam = np.array([10.0, -20.0, 80.0])
    rot = sensing.nadir_optical_rotation(0.7)
    rel = np.stack([x - cam[0], y - cam[1], elev - cam[2]], axis=-1)
    inside = sensing.in_fov(rel, rot, X5S) & (np.linalg.norm(rel, axis=-1) <= sensing.max_detection_range(X5S, TABLE))
    rows, cols = sensing.footprint_window(grid, elev, cam, rot, X5S, sensing.max_detection_range(X5S, TABLE))
    mask = np.zeros(grid.shape, bool)
    mask[rows, cols] = True
    assert np.count_nonzero(inside) > 100
    assert np.all(mask[inside])
    assert np.count_nonzero(mask) < 4 * np.count_nonzero(inside)  # and it is a tight box, not the whole grid


def test_coverage_tilted_camera_far_cells_get_no_credit():
    # A camera looking at the horizon: beyond the range where GSD > 6.5 cm/px the recall is 0.
    grid = GridSpec(-50.0, -400.0, 2.0, 50, 400)
    elev = np.zeros(grid.shape)
    # optical z = north, slightly down; x = east; y = z cross x
    z_axis = np.array([0.0, math.cos(0.2), -math.sin(0.2)])
    x_axis = np.array([1.0, 0.0, 0.0])
    rot = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    s = sensing.sense(grid, elev, (0.0, -390.0, 30.0), 0.0, X5S, TABLE, orientation=rot)
    r_max = sensing.max_detection_range(X5S, TABLE)
    x, y = grid.meshgrid()
    rng = np.sqrt(x**2 + (y + 390.0) ** 2 + 30.0**2)[s.rows, s.cols]
    assert np.any(s.p > 0)
    assert np.all(s.p[rng > r_max] == 0)
    assert np.any(s.seen & (rng > 0.9 * r_max))


def test_coverage_sensing_rejects_bad_input():
    grid = GridSpec(0.0, 0.0, 1.0, 10, 10)
    with pytest.raises(ValueError, match="finite"):
        sensing.sense(grid, np.zeros(grid.shape), (np.nan, 0, 50), 0.0, X5S, TABLE)
    with pytest.raises(ValueError, match="shape"):
        sensing.sense(grid, np.zeros((3, 3)), (0, 0, 50), 0.0, X5S, TABLE)
    with pytest.raises(ValueError, match="horizontal_fov"):
        sensing.camera_spec_from(float("nan"), 0.5, 100, 100)
    with pytest.raises(ValueError, match="image_width"):
        sensing.camera_spec_from(0.5, 0.5, 0, 100)
