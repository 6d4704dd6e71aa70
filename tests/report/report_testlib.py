"""Synthetic mission runs for the report tests, written as real ROS 2 MCAP files.

The MCAP is written with the project's recorder writer (mission_recorder.mcap_writer:
profile ros2, ros2msg schemas with their dependencies) and CDR payloads from
rclpy.serialization, so the report's independent rosbags reader is tested against the
bytes a real run produces. The trajectories are analytic:
uav0 flies a horizontal circle at constant speed and altitude over a tilted plane,
uav1 flies a straight line while its height above terrain oscillates sinusoidally, and
eta rises as 1 - exp(-t / T).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, Polygon
from mission_recorder.mcap_writer import RunWriter
from mission_recorder.selection import OfferedQos, offered_qos_yaml
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sar_interfaces.msg import GeoAnchor, RasterField, SearchArea, SearchStatus, SearchZone, UavSearchStatus


def _type_name(msg) -> str:
    return type(msg).__module__.split(".")[0] + "/msg/" + type(msg).__name__


class McapRun:
    """The recorder's own writing path: RunWriter with real CDR and its embedded schemas."""

    def __init__(self, path: Path):
        self._writer = RunWriter(path, overwrite=True, fsync=False)
        self._qos = offered_qos_yaml([OfferedQos(history=1, depth=10, reliability=1, durability=2)])

    def write(self, topic: str, msg, log_time_ns: int) -> None:
        if not self._writer.has_topic(topic):
            self._writer.add_channel(topic, _type_name(msg), self._qos)
        self._writer.write(topic, serialize_message(msg), log_time_ns)

    def close(self) -> None:
        self._writer.close()


def stamp(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --- the synthetic mission ---------------------------------------------------
DT = 0.1
RADIUS = 50.0
Z_CIRCLE = 60.0                      # uav0 altitude (map z) [m]
PLANE = (5.0, 0.05, -0.03)           # terrain z = a + b x + c y
GRID = dict(origin=(-150.0, -150.0), resolution=5.0, width=60, height=60)
STATUS_PERIOD = 1.0
MIN_HEIGHT = 35.0
LINE_SPEED = 1.5                     # uav1 along +x [m/s]
WOBBLE_PERIOD = 40.0                 # uav1 height oscillation period [s]
LOG_T0 = 1_700_000_000_000_000_000   # wall-clock log time of sim t = 0 [ns]
WALL_PER_SIM = 0.5                   # recorder log time runs at half the sim rate


@dataclass(frozen=True)
class Scenario:
    circle_speed: float   # uav0 [m/s]
    height_mean: float    # uav1 mean height above terrain [m]
    height_amp: float     # uav1 height oscillation amplitude [m]
    with_potential: bool
    eta_time_constant: float  # eta = 1 - exp(-t / T) [s]
    # uav1's controller/status reports the search area as known and this effective minimum
    # height above terrain [m] (None: it reports neither, as a run recorded without them)
    uav1_status_min_height: float | None = None

    @property
    def period(self) -> float:
        return 2 * math.pi * RADIUS / self.circle_speed

    @property
    def steps(self) -> int:
        # two laps of the nominal circle; the same duration for every scenario
        return int(math.floor(2 * (2 * math.pi * RADIUS / 5.0) / DT))

    @property
    def duration(self) -> float:
        return self.steps * DT


NOMINAL = Scenario(circle_speed=5.0, height_mean=45.0, height_amp=5.0, with_potential=True, eta_time_constant=40.0)
BAD = Scenario(circle_speed=12.0, height_mean=45.0, height_amp=15.0, with_potential=False, eta_time_constant=90.0)


def terrain(x, y):
    a, b, c = PLANE
    return a + b * np.asarray(x) + c * np.asarray(y)


def uav0_state(s: Scenario, t: float) -> np.ndarray:
    w = s.circle_speed / RADIUS
    return np.array([RADIUS * math.cos(w * t), RADIUS * math.sin(w * t), Z_CIRCLE])


def uav1_state(s: Scenario, t: float) -> np.ndarray:
    x, y = -90.0 + LINE_SPEED * t, -60.0
    h = s.height_mean + s.height_amp * math.sin(2 * math.pi * t / WOBBLE_PERIOD)
    return np.array([x, y, float(terrain(x, y)) + h])


def _odom(uav: str, t: float, p: np.ndarray, yaw: float) -> Odometry:
    msg = Odometry()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = "map"
    msg.child_frame_id = f"{uav}/base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (float(v) for v in p)
    msg.pose.pose.orientation.z = math.sin(yaw / 2)
    msg.pose.pose.orientation.w = math.cos(yaw / 2)
    return msg


def _raster(name: str, values: np.ndarray, t: float, revision: int) -> RasterField:
    import array

    msg = RasterField()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = "map"
    msg.field_name = name
    msg.units = "m" if name == "elevation" else "1"
    msg.revision = revision
    msg.resolution = GRID["resolution"]
    msg.origin.x, msg.origin.y = GRID["origin"]
    msg.width, msg.height = GRID["width"], GRID["height"]
    data = array.array("f")
    data.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    msg.data = data
    msg.anchor = GeoAnchor(latitude=45.2368, longitude=14.2031, altitude=700.0)
    return msg


def grid_centres() -> tuple[np.ndarray, np.ndarray]:
    res = GRID["resolution"]
    xs = GRID["origin"][0] + (np.arange(GRID["width"]) + 0.5) * res
    ys = GRID["origin"][1] + (np.arange(GRID["height"]) + 0.5) * res
    return np.meshgrid(xs, ys)


def _polygon(points) -> Polygon:
    return Polygon(points=[Point32(x=float(x), y=float(y), z=0.0) for x, y in points])


FLIGHT_AREA = [(-130, -130), (130, -130), (130, 130), (-130, 130)]
NO_FLY = [(100, 100), (125, 100), (125, 125), (100, 125)]
ZONES = {"A": [(0, 0), (100, 0), (100, 100), (0, 100)], "B": [(-100, -100), (0, -100), (-20, 0), (-100, 0)]}


def write_run(path: Path, s: Scenario) -> None:
    out = McapRun(path)

    def log(t: float) -> int:
        return LOG_T0 + int(round(t * WALL_PER_SIM * 1e9))

    X, Y = grid_centres()
    out.write("/terrain/elevation", _raster("elevation", terrain(X, Y), 0.0, 1), log(0.0))
    area = SearchArea()
    area.header.stamp = stamp(0.0)
    area.header.frame_id = "map"
    area.anchor = GeoAnchor(latitude=45.2368, longitude=14.2031, altitude=700.0)
    area.flight_area = _polygon(FLIGHT_AREA)
    area.no_fly_zones = [_polygon(NO_FLY)]
    area.zones = [SearchZone(name=n, polygon=_polygon(p), area=1e4, people=5.0, density=5e-4) for n, p in ZONES.items()]
    area.max_altitude = 150.0
    area.min_height_above_terrain = MIN_HEIGHT
    out.write("/search/area", area, log(0.0))

    domain = (X**2 + Y**2) <= 140.0**2
    n_fields = 0
    for k in range(s.steps + 1):
        t = k * DT
        out.write("/clock", Clock(clock=stamp(t)), log(t))
        for uav, state in (("uav0", uav0_state), ("uav1", uav1_state)):
            p = state(s, t)
            yaw = (s.circle_speed / RADIUS) * t + math.pi / 2 if uav == "uav0" else 0.0
            out.write(f"/{uav}/odom", _odom(uav, t, p, yaw), log(t))
        if k % round(STATUS_PERIOD / DT) == 0:
            eta = 1.0 - math.exp(-t / s.eta_time_constant)
            status = SearchStatus()
            status.header.stamp = stamp(t)
            status.eta = eta
            status.elapsed = t
            status.run_id = "synthetic"
            status.valid = True
            images = int(t // 2.0) + 1
            status.images_total = 2 * images
            for uav, share, speed in (("uav0", 0.6, s.circle_speed), ("uav1", 0.4, LINE_SPEED)):
                status.uavs.append(UavSearchStatus(
                    uav_id=uav, images=images, eta_contribution=share * eta, distance_flown=speed * t,
                    height_above_terrain=50.0, gsd=1.2, footprint_area=5000.0, last_image_stamp=stamp(t),
                ))
            out.write("/search/status", status, log(t))
            # uav0 reports every key, uav1 only some (the report must cope)
            diag0 = DiagnosticStatus(level=DiagnosticStatus.OK, name="uav0/mpc", values=[
                KeyValue(key="solves", value=str(k // 10)), KeyValue(key="fallbacks", value=str(k // 500)),
                KeyValue(key="guard_interventions", value="0"), KeyValue(key="solver_status", value="Solve_Succeeded"),
                KeyValue(key="solve_time_ms", value=f"{3.0 + 0.5 * math.sin(k):.3f}"),
            ])
            out.write("/uav0/controller/status", diag0, log(t))
            diag1 = DiagnosticStatus(level=DiagnosticStatus.OK, name="uav1/mpc", values=[
                KeyValue(key="solves", value=str(k // 10)), KeyValue(key="solver_status", value="ok"),
            ])
            if s.uav1_status_min_height is not None:
                diag1.values += [KeyValue(key="search_area", value="yes"),
                                 KeyValue(key="min_height_above_terrain", value=f"{s.uav1_status_min_height:.2f}")]
            out.write("/uav1/controller/status", diag1, log(t))
        if k % 200 == 0 or k == s.steps:
            n_fields += 1
            frac = min(1.0, t / s.duration)
            coverage = np.where(domain, frac * np.exp(-((X - 30) ** 2 + Y**2) / 5000.0), np.nan)
            out.write("/search/coverage", _raster("coverage", coverage, t, n_fields), log(t))
            out.write("/search/undetected", _raster("undetected", np.where(domain, 1.0 - coverage, np.nan), t, n_fields), log(t))
            if s.with_potential:
                potential = np.where(domain, np.cos(X / 40.0) * np.sin(Y / 30.0), np.nan)
                out.write("/planner/potential", _raster("potential", potential, t, n_fields), log(t))
    out.close()


@pytest.fixture(scope="session")
def runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("report_runs")
    paths = {}
    for name, scenario in (("nominal", NOMINAL), ("bad", BAD)):
        run_dir = base / name
        run_dir.mkdir()
        write_run(run_dir / "run.mcap", scenario)
        paths[name] = run_dir / "run.mcap"
    return paths
