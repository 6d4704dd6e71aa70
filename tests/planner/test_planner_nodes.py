"""hedac_planner and lawnmower_planner as separate processes over DDS: lockstep on epoch
poses from all UAVs, waiting for the first density, the potential against an
independent sparse solve, heading and route; bad parameters stop the node clearly."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from sar_interfaces.msg import HeadingReference, RasterField, SearchArea
from shapely.geometry import Polygon

from ros_testlib import RosSession
from sar_common import names
from sar_common.geodesy import PAPER_HOME
from sar_common.grid import GridSpec
from sar_common.presets import uav_limits
from sar_common.ros import qos
from sar_common.ros.conversions import (
    anchor_to_msg,
    polygon_to_msg,
    raster_from_msg,
    raster_to_msg,
    seconds_to_time,
    time_to_seconds,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_planner_hedac import reference_solve  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "src" / "hedac_planner" / "config"
UAVS = ["uav0", "uav1"]
PRESETS = ["matrice_210_v2", "mavic_2_enterprise_dual"]
FLIGHT_AREA = np.array([[0.0, 0.0], [900.0, 50.0], [850.0, 600.0], [50.0, 650.0]])
NO_FLY = np.array([[400.0, 250.0], [500.0, 250.0], [500.0, 350.0], [400.0, 350.0]])
GRID = GridSpec(-20.0, -20.0, 5.0, 190, 140)  # the coverage grid: 5 m, the planner plans at 10 m


def yaw_of(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose(t: float, x: float, y: float, yaw: float) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = seconds_to_time(t)
    msg.header.frame_id = names.MAP_FRAME
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, 50.0
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


def density(x0: float, y0: float) -> np.ndarray:
    """A blob of undetected probability, NaN outside the flight area (as coverage_node sends)."""
    x, y = GRID.meshgrid()
    m = np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * 60.0**2)) * 1e-5
    area = Polygon(FLIGHT_AREA).difference(Polygon(NO_FLY))
    m[~shapely.contains_xy(area, x, y)] = np.nan
    return m.astype(np.float32).astype(float)


class Driver(RosSession):
    """Test-side participant in its own ROS domain, and the planner process."""

    def __init__(self, domain: int, tmp_path: Path):
        super().__init__(domain, "planner_test_driver")
        self.domain, self.tmp = domain, tmp_path
        self.potentials: list[RasterField] = []
        self.headings: dict[str, list[HeadingReference]] = {u: [] for u in UAVS}
        self.routes: dict[str, list[PathMsg]] = {u: [] for u in UAVS}
        self.node.create_subscription(RasterField, names.POTENTIAL, self.potentials.append, qos.LATEST)
        for u in UAVS:
            self.node.create_subscription(HeadingReference, names.uav_topic(u, names.REFERENCE_HEADING),
                                          self.headings[u].append, qos.RELIABLE)
            self.node.create_subscription(PathMsg, names.uav_topic(u, names.REFERENCE_ROUTE),
                                          self.routes[u].append, qos.RELIABLE)
        self.m_pub = self.node.create_publisher(RasterField, names.UNDETECTED_DENSITY, qos.LATEST)
        self.area_pub = self.node.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
        self.pose_pubs = {u: self.node.create_publisher(PoseStamped, names.uav_topic(u, names.POSE), qos.POSE)
                          for u in UAVS}
        self.proc: subprocess.Popen | None = None
        self.log = tmp_path / "node.log"

    def start(self, module: str, params_file: Path, *extra: str) -> subprocess.Popen:
        args = [sys.executable, "-m", module, "--ros-args", "--params-file", str(params_file),
                "-p", "use_sim_time:=false", "-p", f"uav_ids:=[{','.join(UAVS)}]",
                "-p", f"uav_presets:=[{','.join(PRESETS)}]", *extra]
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain))
        self.proc = subprocess.Popen(args, env=env, stdout=open(self.log, "w"), stderr=subprocess.STDOUT)
        return self.watch(self.proc, self.log)

    def wait_for_node(self):
        pubs = list(self.pose_pubs.values()) + [self.area_pub]
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), 30.0, "the planner's subscriptions")

    def publish_area(self):
        msg = SearchArea()
        msg.header.frame_id = names.MAP_FRAME
        msg.anchor = anchor_to_msg(PAPER_HOME)
        msg.flight_area = polygon_to_msg(FLIGHT_AREA)
        msg.no_fly_zones = [polygon_to_msg(NO_FLY)]
        self.area_pub.publish(msg)

    def publish_m(self, m: np.ndarray, t: float, revision: int):
        self.m_pub.publish(raster_to_msg(GRID, m, "undetected", "1/m^2", PAPER_HOME, seconds_to_time(t), revision))

    def publish_pose(self, uav: str, t: float, x: float, y: float, yaw: float):
        self.pose_pubs[uav].publish(pose(t, x, y, yaw))

    def close(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        super().close()


@pytest.fixture
def driver_factory(tmp_path, ros_domain):
    drivers = []

    def make() -> Driver:
        drivers.append(Driver(ros_domain, tmp_path))
        return drivers[-1]

    yield make
    for d in drivers:
        d.close()


def expected_potential(m: np.ndarray, alpha: float, beta: float) -> tuple[GridSpec, np.ndarray]:
    """Independent pipeline: 2 x 2 block means (cells at least half valid), the flyable-area
    test at the 10 m cell centres, and a sparse solve assembled cell by cell."""
    coarse = GridSpec(GRID.origin_x, GRID.origin_y, 10.0, GRID.width // 2, GRID.height // 2)
    blocks = m.reshape(coarse.height, 2, coarse.width, 2)
    valid = np.isfinite(blocks).sum(axis=(1, 3))
    with np.errstate(invalid="ignore"):
        mean = np.nansum(blocks, axis=(1, 3)) / valid
    x, y = coarse.meshgrid()
    area = Polygon(FLIGHT_AREA).difference(Polygon(NO_FLY))
    mask = (valid >= 2) & shapely.contains_xy(area, x, y)
    return coarse, reference_solve(mask, 10.0, alpha, beta, np.where(mask, mean, np.nan))


def check_route(path: PathMsg, t: float, x: float, y: float, preset: str, horizon: float = 30.0, step: float = 0.5):
    limits = uav_limits(preset)
    assert path.header.frame_id == names.MAP_FRAME
    assert time_to_seconds(path.header.stamp) == pytest.approx(t)
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in path.poses])
    yaws = np.array([yaw_of(p.pose.orientation) for p in path.poses])
    assert np.allclose(pts[0], [x, y])
    chords = np.hypot(*np.diff(pts, axis=0).T)
    assert np.all(chords <= limits.horizontal_speed_max * step + 1e-6)
    assert np.sum(chords) >= 0.95 * limits.horizontal_speed_max * horizon
    # Orientation: the heading the UAV flies each step along.
    d = np.diff(pts, axis=0)
    moving = chords > 1e-6
    err = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - yaws[1:])))
    assert np.all(np.abs(err[moving]) < 1e-5)
    assert time_to_seconds(path.poses[-1].header.stamp) == pytest.approx(t + (len(pts) - 1) * step)
    return pts, yaws


def test_hedac_node_lockstep_potential_and_routes(driver_factory):
    d = driver_factory()
    d.start("hedac_planner.hedac_planner_node", CONFIG / "hedac_planner.yaml")
    d.wait_for_node()
    start = {"uav0": (100.0, 100.0, 0.0), "uav1": (700.0, 500.0, math.pi)}

    # Poses at epoch 0 before any density: nothing is published.
    for u in UAVS:
        d.publish_pose(u, 0.0, *start[u])
    d.spin_until(lambda: "waiting for the first undetected density" in d.log.read_text(), 30.0,
                 "the planner saying what it waits for")
    d.spin_for(0.5)
    assert not d.potentials and not any(d.routes.values())

    # The density (and the area) arrive: the pending epoch 0 is planned.
    d.publish_area()
    m = density(650.0, 150.0)
    d.publish_m(m, 0.0, 1)
    d.spin_until(lambda: d.potentials and all(d.routes[u] and d.headings[u] for u in UAVS), 20.0, "epoch 0 outputs")
    potential = d.potentials[-1]
    assert potential.field_name == "potential" and potential.revision == 0
    assert time_to_seconds(potential.header.stamp) == 0.0
    grid, u = raster_from_msg(potential)
    params = yaml.safe_load((CONFIG / "hedac_planner.yaml").read_text())["hedac_planner"]["ros__parameters"]
    coarse, expected = expected_potential(m, params["alpha"], params["beta"])
    assert grid == coarse
    assert np.array_equal(np.isnan(u), np.isnan(expected))
    err = np.nanmax(np.abs(u - expected)) / np.nanmax(np.abs(expected))
    assert err < 1e-5, f"potential relative error {err:.2e} (float32 transport)"

    area = Polygon(FLIGHT_AREA).difference(Polygon(NO_FLY))
    for uav, preset in zip(UAVS, PRESETS):
        ref = d.headings[uav][-1]
        x, y, _ = start[uav]
        assert ref.uav_id == uav and ref.planner == "hedac"
        assert time_to_seconds(ref.header.stamp) == 0.0
        to_blob = math.atan2(150.0 - y, 650.0 - x)
        assert abs(math.remainder(ref.heading - to_blob, 2 * math.pi)) < math.radians(25)
        assert ref.heading == pytest.approx(math.atan2(ref.gradient.y, ref.gradient.x))
        pts, yaws = check_route(d.routes[uav][-1], 0.0, x, y, preset)
        assert shapely.contains_xy(area, pts[:, 0], pts[:, 1]).all()
        # The turning law: never more than yaw_rate_max * step per step.
        limits = uav_limits(preset)
        turns = np.abs(np.angle(np.exp(1j * np.diff(yaws))))
        assert np.all(turns <= limits.yaw_rate_max * 0.5 + 1e-6)

    # Not an epoch boundary, or not all UAVs: no plan.
    n_routes = len(d.routes["uav0"])
    for u in UAVS:
        d.publish_pose(u, 1.3, *start[u])
    d.publish_pose("uav0", 2.0, 110.0, 100.0, 0.0)
    d.spin_for(1.0)
    assert len(d.routes["uav0"]) == n_routes
    d.publish_pose("uav1", 2.0, 690.0, 500.0, math.pi)
    d.spin_until(lambda: len(d.routes["uav0"]) > n_routes and len(d.routes["uav1"]) > n_routes, 10.0, "epoch 2")
    assert time_to_seconds(d.routes["uav1"][-1].header.stamp) == pytest.approx(2.0)
    check_route(d.routes["uav0"][-1], 2.0, 110.0, 100.0, PRESETS[0])
    assert len(d.potentials) == 1  # m did not change: u is not recomputed nor resent

    # A new density moves the pull; the potential comes with the next epoch.
    d.publish_m(density(150.0, 550.0), 2.5, 2)
    d.spin_for(0.5)
    for u in UAVS:
        d.publish_pose(u, 3.0, *start[u])
    d.spin_until(lambda: len(d.potentials) == 2 and len(d.headings["uav1"]) > n_routes + 1, 10.0, "epoch 3")
    assert d.potentials[-1].revision == 3
    x, y, _ = start["uav1"]
    heading = d.headings["uav1"][-1].heading
    assert abs(math.remainder(heading - math.atan2(550.0 - y, 150.0 - x), 2 * math.pi)) < math.radians(25)

    # A malformed density is refused; the node keeps planning on the last good one.
    bad = raster_to_msg(GRID, density(150.0, 550.0), "undetected", "1/m^2", PAPER_HOME, seconds_to_time(3.5), 3)
    bad.width = GRID.width + 1
    d.m_pub.publish(bad)
    n = len(d.routes["uav0"])
    for u in UAVS:
        d.publish_pose(u, 4.0, *start[u])
    d.spin_until(lambda: len(d.routes["uav0"]) > n, 10.0, "epoch 4 after a malformed density")
    assert "ignoring malformed density" in d.log.read_text()
    d.m_pub.publish(b"\x00\x01\x00\x00garbage")  # bytes that are no RasterField at all: logged too
    d.spin_until(lambda: "ignoring a density on /search/undetected: 12 bytes are no sar_interfaces/msg/RasterField"
                 in d.log.read_text(), 10.0, "the undecodable density logged")
    assert len(d.potentials) == 2
    assert d.proc.poll() is None


@pytest.mark.parametrize(
    "args, message",
    [
        (["-p", "alpha:=-1.0"], "alpha"),
        (["-p", "beta:=0.0"], "beta"),
        (["-p", "uav_presets:=[no_such_uav]"], "no_such_uav"),
        (["-p", "uav_ids:=[uav0,uav1]"], "'uav_presets' has 1 entries for 2 UAV ids"),
    ],
)
def test_hedac_node_refuses_bad_parameters(tmp_path, ros_domain, args, message):
    cmd = [sys.executable, "-m", "hedac_planner.hedac_planner_node", "--ros-args",
           "--params-file", str(CONFIG / "hedac_planner.yaml"), *args]
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    from sar_common.ros.node_main import EXIT_BAD_PARAMETER

    assert result.returncode == EXIT_BAD_PARAMETER
    assert "[hedac_planner]: bad parameter:" in result.stderr and message in result.stderr
    assert "Traceback" not in result.stderr


def test_lawnmower_node_routes_without_potential(driver_factory):
    d = driver_factory()
    d.start("hedac_planner.lawnmower_planner_node", CONFIG / "lawnmower_planner.yaml",
            "-p", "camera_presets:=[zenmuse_x5s,mavic_2_enterprise_dual]", "-p", "route_horizon:=60.0")
    d.wait_for_node()
    for u in UAVS:
        d.publish_pose(u, 0.0, -100.0, -100.0, 0.0)
    # The node says it waits when the poses would have let it plan (a fixed 1 s spin was too
    # short on a busy machine); no route may have gone out by then.
    d.spin_until(lambda: "waiting for the search area" in d.log.read_text(), 20.0, "the 'waiting for the search area' log")
    assert not any(d.routes.values())
    d.publish_area()
    d.spin_until(lambda: all(d.routes[u] and d.headings[u] for u in UAVS), 20.0, "lawnmower routes")
    area = Polygon(FLIGHT_AREA).difference(Polygon(NO_FLY))
    firsts = []
    for uav, preset in zip(UAVS, PRESETS):
        ref = d.headings[uav][-1]
        assert ref.planner == "lawnmower" and ref.gradient.x == 0.0 and ref.gradient.y == 0.0
        pts, yaws = check_route(d.routes[uav][-1], 0.0, -100.0, -100.0, preset, horizon=60.0)
        assert ref.heading == pytest.approx(yaws[0])
        # From home the route reaches the pattern, which then stays in the flyable area.
        inside = shapely.contains_xy(area.buffer(0.5), pts[:, 0], pts[:, 1])
        first = int(np.argmax(inside))
        assert first > 0 and inside[first:].all()
        firsts.append(pts[first])
    # The two UAVs fly different bands of the area.
    assert np.hypot(*(firsts[0] - firsts[1])) > 50.0
    d.spin_for(0.5)
    assert not d.potentials
    # The next epoch continues along the pattern from the new position.
    n = len(d.routes["uav0"])
    p = d.routes["uav0"][-1].poses[20].pose.position
    d.publish_pose("uav0", 1.0, p.x, p.y, 0.0)
    d.publish_pose("uav1", 1.0, -100.0, -100.0, 0.0)
    d.spin_until(lambda: len(d.routes["uav0"]) > n, 10.0, "lawnmower epoch 1")
    check_route(d.routes["uav0"][-1], 1.0, p.x, p.y, PRESETS[0], horizon=60.0)


def test_planner_gets_the_boundary_pose_sent_before_it_joined(driver_factory):
    """A ground station matched again after a radio cut is a late joiner: the pose of the
    latest epoch boundary, sent before its reader matched, still reaches it (POSE keeps
    50 poses of history), so the lockstep planner plans that epoch without a new boundary."""
    d = driver_factory()
    d.publish_area()
    for t in (1.0, 1.1, 1.2):
        for u in UAVS:
            d.publish_pose(u, t, -100.0, -100.0, 0.0)
    d.spin_for(0.2)
    d.start("hedac_planner.lawnmower_planner_node", CONFIG / "lawnmower_planner.yaml",
            "-p", "camera_presets:=[zenmuse_x5s,mavic_2_enterprise_dual]")
    d.spin_until(lambda: all(d.routes[u] for u in UAVS), 30.0, "routes of epoch 1 from the history")
    for u in UAVS:
        assert [time_to_seconds(r.header.stamp) for r in d.routes[u]] == [pytest.approx(1.0)]


def test_hedac_node_free_running_plans_on_a_timer(driver_factory):
    """lockstep false (wall time, MAVLink bridge): epochs come from a timer every
    planning_period, from the latest pose of every UAV, whatever its stamp."""
    d = driver_factory()
    d.start("hedac_planner.hedac_planner_node", CONFIG / "hedac_planner.yaml",
            "-p", "lockstep:=false", "-p", "planning_period:=0.5")
    d.wait_for_node()
    d.publish_area()
    d.publish_m(density(650.0, 150.0), 0.0, 1)
    # Only one UAV's pose (and not on an epoch boundary): no plan.
    d.publish_pose("uav0", 12.37, 100.0, 100.0, 0.0)
    d.spin_for(1.5)
    assert not any(d.routes.values())
    d.publish_pose("uav1", 12.41, 700.0, 500.0, math.pi)
    d.spin_until(lambda: all(d.routes[u] for u in UAVS), 10.0, "free-running routes")
    first = d.routes["uav0"][-1]
    t_first = time_to_seconds(first.header.stamp)
    assert abs(t_first - time.time()) < 5.0, "the epoch is the node's (wall) time"
    check_route(first, t_first, 100.0, 100.0, PRESETS[0])
    # Routes keep coming on the timer without new poses ...
    # (counted by their stamps, not in a wall-clock window: a busy machine delays the timer)
    n = len(d.routes["uav0"])
    d.spin_until(lambda: len(d.routes["uav0"]) >= n + 3, 20.0, "three more routes on the timer")
    stamps = [time_to_seconds(p.header.stamp) for p in d.routes["uav0"][n - 1:]]
    assert np.all(np.diff(stamps) > 0.3)  # one per planning_period (0.5 s), never faster
    # ... and the next ones start from the latest pose.
    d.publish_pose("uav0", 13.01, 130.0, 120.0, 0.0)
    d.spin_until(lambda: abs(d.routes["uav0"][-1].poses[0].pose.position.x - 130.0) < 1e-6, 5.0,
                 "a route from the new position")
    last = d.routes["uav0"][-1]
    check_route(last, time_to_seconds(last.header.stamp), 130.0, 120.0, PRESETS[0])
    assert d.proc.poll() is None


def test_free_running_epochs_need_every_uav():
    from hedac_planner.epochs import FreeRunningEpochs

    gate = FreeRunningEpochs(["a", "b"], 1.0)
    gate.offer("a", 3.3, "a0")
    assert gate.tick(10.0) is None and gate.unplanned() is None
    gate.offer("b", 0.7, "b0")
    gate.offer("c", 0.7, "ignored")
    assert gate.tick(10.5) == 0 and gate.time_of(0) == 10.5 and gate.states == {"a": "a0", "b": "b0"}
    assert gate.unplanned() == 0
    gate.mark_planned(0)
    gate.offer("a", 4.0, "a1")
    assert gate.tick(11.5) == 1 and gate.states["a"] == "a1" and gate.unplanned() == 1
    with pytest.raises(ValueError):
        FreeRunningEpochs(["a"], 0.0)
