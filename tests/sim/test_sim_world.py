"""sim_uav's world without ROS (sim_uav.world): capture schedule, braking after a missed
setpoint, ground clamp, setpoint acceptance and counters, people, determinism."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from sar_common.grid import GridSpec
from sar_common.presets import camera_spec
from sim_uav import people as people_model
from sim_uav import world as w
from sim_uav.kinematics import HOVER, Setpoint

GROUND = 100.0
GRID = GridSpec(-500.0, -500.0, 10.0, 100, 100)  # 1 km square around home
ZONES = [people_model.ZoneSpec("A", np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]]), 25.0),
         people_model.ZoneSpec("B", np.array([[-300.0, -300.0], [-100.0, -300.0], [-200.0, -100.0]]), 10.0)]


def package_defaults() -> dict:
    """sim_uav's parameters as its package YAML gives them."""
    path = Path(__file__).resolve().parents[2] / "src" / "sim_uav" / "config" / "sim_uav.yaml"
    return yaml.safe_load(path.read_text())["sim_uav"]["ros__parameters"]


def make_world(terrain: np.ndarray | None = None, **params) -> w.SimWorld:
    world = w.SimWorld.from_parameters({**package_defaults(), **params})
    world.set_terrain(GRID, np.full(GRID.shape, GROUND) if terrain is None else terrain)
    world.start()
    return world


def fly(world: w.SimWorld, steps: int, setpoint: tuple[float, float, float, float]) -> list:
    """``steps`` lockstep steps, every vehicle answering each state with ``setpoint``."""
    captures = []
    for _ in range(steps):
        for v in world.vehicles:
            assert world.accept_setpoint(v, world.now_ns, *setpoint) == w.ACCEPTED
        captures += world.advance()
    return captures


# --------------------------------------------------------------------------- capture schedule
def test_captures_at_the_cameras_interval_exactly():
    preset = camera_spec("zenmuse_x5s")
    world = make_world(uav_ids=["uav0", "uav1"], capture_interval=[0.0, 0.25], start_height=40.0)
    caps = fly(world, 50, (4.0, 1.0, 0.0, 0.1))  # 5 s
    by_uav = {u: [c for c in caps if c.vehicle.uav_id == u] for u in ("uav0", "uav1")}
    # uav0: the preset's interval; uav1: 0.25 s, at exact multiples (integer ns)
    interval_ns = round(preset.capture_interval * w.NS)
    k0 = 5 * w.NS // interval_ns
    assert k0 >= 2 and [c.t_ns for c in by_uav["uav0"]] == [j * interval_ns for j in range(1, k0 + 1)]
    assert [c.t_ns for c in by_uav["uav1"]] == [j * 250_000_000 for j in range(1, 21)]
    assert [c.sequence for c in by_uav["uav1"]] == list(range(1, 21))
    assert world.counters()["uav1"]["captures"] == 20 and world.counters()["uav0"]["captures"] == k0
    for c in caps:
        assert c.state.t == c.t_ns / w.NS
        assert len(c.orientation) == 4 and math.isclose(math.fsum(q * q for q in c.orientation), 1.0)


def test_capture_pose_lies_inside_its_step():
    world = make_world(capture_interval=[0.25], start_height=40.0)
    fly(world, 30, (5.0, 0.0, 0.0, 0.0))    # settle to 5 m/s east
    v = world.vehicles[0]
    for _ in range(10):
        before = v.state
        for c in fly(world, 1, (5.0, 0.0, 0.0, 0.0)):
            assert before.t < c.state.t <= v.state.t
            assert before.x < c.state.x <= v.state.x
            if c.t_ns == world.now_ns:  # a capture on the step is the step's state
                assert (c.state.x, c.state.y, c.state.z) == (v.state.x, v.state.y, v.state.z)
            else:  # near-constant speed: position in proportion to the time into the step
                f = (c.state.t - before.t) / (v.state.t - before.t)
                assert c.state.x == pytest.approx(before.x + f * (v.state.x - before.x), abs=1e-3)


def test_several_captures_in_one_step():
    world = make_world(capture_interval=[0.04])
    caps = world.advance()
    assert [c.t_ns for c in caps] == [40_000_000, 80_000_000]
    assert [c.t_ns for c in world.advance()] == [120_000_000, 160_000_000, 200_000_000]


# --------------------------------------------------------------------------- missed setpoints
def test_missed_setpoint_brakes_towards_hover():
    world = make_world(start_height=40.0, setpoint_decay_time=1.0)
    v = world.vehicles[0]
    fly(world, 5, (10.0, 0.0, 2.0, 0.3))   # still accelerating: slower than commanded
    assert 0.0 < v.state.vx < 10.0
    f = math.exp(-0.1 / 1.0)
    vx, vz = v.state.vx, v.state.vz
    world.miss_setpoint(v)
    # capped at the current velocity (no further speed-up), then decayed
    assert v.held.vx == pytest.approx(vx * f) and v.held.vz == pytest.approx(vz * f)
    assert v.held.yaw_rate == pytest.approx(0.3 * f)
    assert v.setpoint_timeouts == 1
    speeds = []
    for _ in range(80):
        world.advance()
        world.miss_setpoint(v)
        speeds.append(v.state.horizontal_speed)
    assert all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:]))  # never speeds up again
    assert speeds[-1] < 0.01 * vx
    assert world.counters()["uav0"]["setpoint_timeouts"] == 81


def test_missed_setpoint_without_decay_is_hover():
    world = make_world(start_height=40.0, setpoint_decay_time=0.0)
    v = world.vehicles[0]
    fly(world, 20, (5.0, 0.0, 0.0, 0.0))
    world.miss_setpoint(v)
    assert v.held == HOVER


# --------------------------------------------------------------------------- the ground
def test_ground_clamp_stops_the_descent_on_the_terrain():
    world = make_world(start_height=300.0, uav_presets=["matrice_210_v2"])
    v = world.vehicles[0]
    assert v.state.z == GROUND + 300.0
    # far above every terrain nearby the ground is not even sampled
    assert world.ground(0.0, 0.0, v.state.z) == -math.inf and world.ground(0.0, 0.0) == GROUND
    heights = []
    for _ in range(1500):
        for u in world.vehicles:
            world.accept_setpoint(u, world.now_ns, 1.0, 0.0, -10.0, 0.0)
        world.advance()
        heights.append(v.state.z)
    assert min(heights) == pytest.approx(GROUND, abs=1e-9) == v.state.z  # touched down, never below
    assert v.state.vz == 0.0


def test_no_clamp_where_the_terrain_is_unknown():
    terrain = np.full(GRID.shape, GROUND)
    terrain[40:60, 40:60] = np.nan            # a hole around home
    world = make_world(terrain, start_height=5.0)
    assert world.start() == ["uav0"]          # no terrain at the start point: z = start_height
    assert world.vehicles[0].state.z == 5.0
    fly(world, 50, (0.0, 0.0, -2.0, 0.0))
    assert world.vehicles[0].state.z < 0.0
    with pytest.raises(ValueError, match="finite"):
        world.set_terrain(GRID, np.full(GRID.shape, np.nan))


# --------------------------------------------------------------------------- setpoints, counters
def test_setpoint_acceptance_and_counters():
    world = make_world(start_yaw=math.pi / 2, start_height=40.0)
    v = world.vehicles[0]
    fly(world, 3, (0.0, 0.0, 0.0, 0.0))
    now = world.now_ns
    assert world.accept_setpoint(v, now - world.dt_ns, 1.0, 0.0, 0.0, 0.0) == w.STALE
    assert world.accept_setpoint(v, now + world.dt_ns, 1.0, 0.0, 0.0, 0.0) == w.FUTURE
    assert v.answered_ns == now - world.dt_ns        # ignored: the last accepted one still counts
    assert world.accept_setpoint(v, now, 1.0, 2.0, 0.5, 0.1, "elsewhere") == w.BAD_FRAME
    assert v.held == HOVER
    assert world.accept_setpoint(v, now, math.nan, 0.0, 0.0, 0.0, "map") == w.NON_FINITE
    assert v.held == HOVER
    # body frame at yaw 90 deg: forward is north
    assert world.accept_setpoint(v, now, 2.0, 0.0, 0.5, 0.1, "uav0/base_link") == w.ACCEPTED
    assert v.held.vx == pytest.approx(0.0, abs=1e-12) and v.held.vy == pytest.approx(2.0)
    assert (v.held.vz, v.held.yaw_rate) == (0.5, 0.1) and v.answered_ns == now
    assert world.accept_setpoint(v, now, 3.0, -1.0, 0.0, 0.0, "map") == w.ACCEPTED
    assert v.held == Setpoint(3.0, -1.0, 0.0, 0.0)
    counts = world.counters()["uav0"]
    assert (counts["stale_setpoints"], counts["future_setpoints"], counts["bad_frame_setpoints"],
            counts["rejected_setpoints"], counts["setpoint_timeouts"]) == (1, 1, 1, 1, 0)


def test_free_running_takes_any_stamp():
    world = make_world(lockstep=False)
    v = world.vehicles[0]
    world.advance()
    assert world.accept_setpoint(v, 0, 1.0, 0.0, 0.0, 0.0) == w.ACCEPTED
    assert world.accept_setpoint(v, 10 * w.NS, 2.0, 0.0, 0.0, 0.0) == w.ACCEPTED
    assert v.held.vx == 2.0 and v.stale_setpoints == v.future_setpoints == 0


# --------------------------------------------------------------------------- people
def test_people_placement_is_deterministic_per_seed():
    a, b, c = make_world(people_seed=7), make_world(people_seed=7), make_world(people_seed=8)
    pa, pb, pc = (x.place_people(ZONES) for x in (a, b, c))
    assert len(pa) == 78 + 2
    assert np.array_equal(a.ground_truth(), b.ground_truth())
    assert not np.array_equal(a.ground_truth()[:, :2], c.ground_truth()[:, :2])
    assert a.place_people(ZONES[:1]) is pa          # placed once: a re-sent area moves no one
    truth = a.ground_truth()
    assert truth[:, 2] == pytest.approx(np.full(len(truth), GROUND), abs=1e-9)  # on the terrain
    assert sum(p.zone == "A" for p in pa) == 56 and sum(p.zone == "home" for p in pa) == 2


def test_ground_truth_without_terrain_and_while_walking():
    terrain = np.full(GRID.shape, GROUND)
    terrain[50:, 50:] = np.nan                       # zone A has no terrain
    world = make_world(terrain, people_walk_speed=0.5, ground_truth_period=1.0, start_offsets=[-400.0, -400.0])
    world.place_people(ZONES)
    truth = world.ground_truth()
    in_hole = (truth[:, 0] > 5.0) & (truth[:, 1] > 5.0)
    on_ground = (truth[:, 0] < -20.0) | (truth[:, 1] < -20.0)
    assert in_hole.sum() > 20 and on_ground.sum() > 10
    assert np.all(np.isnan(truth[in_hole, 2])) and np.allclose(truth[on_ground, 2], GROUND)
    assert not world.ground_truth_due()
    for _ in range(9):
        world.advance()
        assert not world.ground_truth_due()
    world.advance()
    assert world.ground_truth_due()                  # 1 s later: walking people are due again
    moved = world.ground_truth()
    assert not np.array_equal(moved[:, :2], truth[:, :2]) and not world.ground_truth_due()
    still = make_world()
    still.place_people(ZONES)
    for _ in range(100):
        still.advance()
    assert not still.ground_truth_due()              # nobody walks: one ground truth is enough


# --------------------------------------------------------------------------- determinism, parameters
def test_same_parameters_same_trajectory_and_noise():
    runs = []
    for seed in (3, 3, 4):
        world = make_world(uav_ids=["a", "b"], seed=seed, odometry_noise_std=0.5, start_height=20.0)
        odometry = []
        for k in range(200):
            for i, v in enumerate(world.vehicles):
                world.accept_setpoint(v, world.now_ns, 6.0 * math.cos(0.05 * k) + i, 4.0 * math.sin(0.03 * k),
                                      1.0 if k < 40 else -0.5, 0.3 * math.sin(0.1 * k))
            world.advance()
            odometry += [world.odometry_position(v.state) for v in world.vehicles]
        runs.append(([v.state for v in world.vehicles], odometry))
    assert runs[0] == runs[1]
    assert runs[2][0] == runs[0][0] and runs[2][1] != runs[0][1]   # the seed moves only the noise
    exact = make_world()
    s = exact.vehicles[0].state
    assert exact.odometry_position(s) == (s.x, s.y, s.z)


@pytest.mark.parametrize("params, message", [
    ({"uav_ids": []}, "'uav_ids' is empty"),
    ({"uav_ids": ["0uav"]}, "invalid UAV id"),
    ({"uav_ids": ["a", "a"]}, "duplicates"),
    ({"uav_ids": ["a", "b"], "camera_presets": ["zenmuse_x5s"] * 3}, "parameter 'camera_presets'"),
    ({"uav_presets": ["no_such_uav"]}, "unknown UAV preset 'no_such_uav'"),
    ({"start_offsets": [1.0]}, "pairs"),
    ({"start_offsets": [math.inf, 0.0]}, "finite"),
    ({"capture_interval": [math.inf]}, "capture interval"),
])
def test_bad_parameters_are_named(params, message):
    with pytest.raises(ValueError, match=message):
        w.SimWorld.from_parameters({**package_defaults(), **params})


def test_start_offsets_and_spacing():
    world = make_world(uav_ids=["a", "b", "c"], start_offsets=[10.0, -20.0], start_spacing=7.0, start_height=3.0)
    assert [(v.state.x, v.state.y, v.state.z) for v in world.vehicles] == [
        (10.0, -20.0, GROUND + 3.0), (7.0, 0.0, GROUND + 3.0), (14.0, 0.0, GROUND + 3.0)]


def test_camera_intrinsics_of_the_downscaled_camera():
    from sim_uav.camera_render import scaled_spec

    spec = camera_spec("zenmuse_x5s")
    small = scaled_spec(spec, 8.0)
    assert (small.image_width, small.image_height) == (660, 371)
    fx, fy, cx, cy = w.camera_intrinsics(small)
    # same FOV as the full sensor: fx scales with the width, so the GSD is 8 x the preset's
    assert fx == pytest.approx(330.0 / math.tan(spec.horizontal_fov / 2))
    assert fy == pytest.approx(185.5 / math.tan(spec.vertical_fov / 2))
    assert w.camera_intrinsics(spec)[0] / fx == pytest.approx(8.0)
    assert (cx, cy) == (329.5, 185.0)
