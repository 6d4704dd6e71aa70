"""The bridge node with the simulator in the loop, as separate processes over DDS and UDP:
the bridge arms, takes off and enters OFFBOARD on the first setpoints; setpoints move the
simulated aircraft and odometry comes back in map; a setpoint below the minimum height or
out of the geofence is clamped and counted in mavlink/status, a NaN one replaced by a
hover; when the setpoints stop the bridge stops streaming and the autopilot holds."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from sar_interfaces.msg import RasterField, SearchArea
from sensor_msgs.msg import BatteryState, NavSatFix

from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.ros import qos
from sar_common.ros.conversions import anchor_to_msg, polygon_to_msg, raster_to_msg

PARAMS = Path(__file__).resolve().parents[2] / "src" / "mavlink_bridge" / "config" / "mavlink_bridge.yaml"
HOME = GeoAnchor(45.2368, 14.2031, 250.0)
UAV = "uav0"
FENCE = 40.0          # flight area: square of half-side FENCE [m]
H_MIN = 10.0          # min height above terrain [m]
TAKEOFF = 15.0


class Harness:
    def __init__(self, domain: int, port: int, tmp: Path):
        self.domain, self.port, self.tmp = domain, port, tmp
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("mavlink_bridge_test_driver", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.odom: list[Odometry] = []
        self.status: list[DiagnosticStatus] = []
        self.fixes: list[NavSatFix] = []
        self.batteries: list[BatteryState] = []
        t = lambda rel: names.uav_topic(UAV, rel)  # noqa: E731
        self.node.create_subscription(Odometry, t(names.ODOMETRY), self.odom.append, qos.RELIABLE)
        self.node.create_subscription(DiagnosticStatus, t("mavlink/status"), self.status.append, qos.RELIABLE)
        self.node.create_subscription(NavSatFix, t("gps/fix"), self.fixes.append, qos.RELIABLE)
        self.node.create_subscription(BatteryState, t("battery"), self.batteries.append, qos.RELIABLE)
        self.setpoint_pub = self.node.create_publisher(TwistStamped, t(names.SETPOINT), qos.RELIABLE)
        self.area_pub = self.node.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
        self.terrain_pub = self.node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []

    def spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain))
        log = self.tmp / f"{name}.log"
        self.logs.append(log)
        proc = subprocess.Popen(args, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def log_text(self) -> str:
        return "\n".join(f"--- {p.name} ---\n{p.read_text()}" for p in self.logs if p.exists())

    def spin_until(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.02)
        raise AssertionError(f"timed out waiting for {what}\n{self.log_text()}")

    def fly(self, velocity, seconds: float, rate: float = 10.0):
        """Play the controller: publish an ENU velocity setpoint at `rate` for `seconds`."""
        msg = TwistStamped()
        msg.header.frame_id = names.MAP_FRAME
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(v) for v in velocity)
        end = time.monotonic() + seconds
        next_send = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_send:
                msg.header.stamp = self.node.get_clock().now().to_msg()
                self.setpoint_pub.publish(msg)
                next_send = time.monotonic() + 1.0 / rate
            self.executor.spin_once(timeout_sec=0.01)

    def last_status(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.status[-1].values} if self.status else {}

    def position(self) -> np.ndarray:
        p = self.odom[-1].pose.pose.position
        return np.array([p.x, p.y, p.z])

    def close(self):
        try:
            for proc in self.procs:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            for proc in self.procs:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        finally:
            self.node.destroy_node()
            rclpy.shutdown(context=self.ctx)


@pytest.fixture
def harness(tmp_path):
    h = Harness(71, 14660, tmp_path)
    yield h
    h.close()


def _scene(h: Harness):
    area = SearchArea()
    area.header.frame_id = names.MAP_FRAME
    area.anchor = anchor_to_msg(HOME)
    area.flight_area = polygon_to_msg(np.array([[-FENCE, -FENCE], [FENCE, -FENCE], [FENCE, FENCE], [-FENCE, FENCE]]))
    area.max_altitude = 60.0
    area.min_height_above_terrain = H_MIN
    h.area_pub.publish(area)
    grid = GridSpec(-100.0, -100.0, 5.0, 40, 40)
    h.terrain_pub.publish(raster_to_msg(grid, np.zeros(grid.shape), "elevation", "m", HOME, revision=1))


def test_bridge_flies_the_simulator_and_clamps_setpoints(harness):
    h = harness
    h.spawn("sim", [sys.executable, "-m", "mavlink_bridge.vehicle_sim", "--listen", f"udpin:127.0.0.1:{h.port}",
                    "--home", str(HOME.latitude), str(HOME.longitude), str(HOME.altitude),
                    "--param", "MPC_TKO_SPEED=4.0", "--duration", "120"])
    h.spawn("bridge", [sys.executable, "-m", "mavlink_bridge.bridge_node", "--ros-args", "--params-file", str(PARAMS),
                       "-p", f"uav_id:={UAV}", "-p", f"connection_url:=udpout:127.0.0.1:{h.port}",
                       "-p", f"takeoff_height:={TAKEOFF}", "-p", "heartbeat_period:=0.2",
                       "-p", "geofence_margin:=5.0", "-p", "status_period:=0.2"])
    h.spin_until(lambda: h.setpoint_pub.get_subscription_count() > 0, 20.0, "the bridge's setpoint subscription")
    # Before the search area: setpoints are dropped (no fence, no terrain), nothing flies.
    h.spin_until(lambda: h.last_status().get("link") == "up", 10.0, "link up")
    h.fly((0.0, 0.0, 0.0), 0.5)
    h.spin_until(lambda: int(h.last_status().get("setpoints_dropped", 0)) > 0, 3.0, "dropped setpoints")
    assert h.last_status()["armed"] == "false" and h.last_status()["limits_ready"] == "false"

    _scene(h)
    h.spin_until(lambda: h.odom and h.last_status().get("anchor_source") == "search_area", 10.0, "odometry in map")
    o = h.odom[-1]
    assert o.header.frame_id == names.MAP_FRAME and o.child_frame_id == f"{UAV}/base_link"
    assert np.allclose(h.position(), 0.0, atol=0.05)            # on the ground at the home point
    h.spin_until(lambda: h.fixes and h.batteries, 5.0, "gps/fix and battery")
    assert h.fixes[-1].latitude == pytest.approx(HOME.latitude, abs=1e-6)
    assert h.fixes[-1].altitude == pytest.approx(HOME.altitude, abs=0.01)
    assert 0.0 < h.batteries[-1].percentage <= 1.0 and h.batteries[-1].voltage > 10.0

    # First setpoints: arm, take off to TAKEOFF, enter OFFBOARD.
    deadline = time.monotonic() + 25.0
    while h.last_status().get("in_control") != "true" and time.monotonic() < deadline:
        h.fly((0.0, 0.0, 0.0), 0.2)
    assert h.last_status().get("in_control") == "true", h.log_text()
    assert h.position()[2] == pytest.approx(TAKEOFF, abs=1.5)

    # Setpoints move the aircraft: 3 m/s east.
    x0 = h.position()[0]
    h.fly((3.0, 0.0, 0.0), 2.5)
    assert h.position()[0] - x0 > 4.0
    assert h.odom[-1].twist.twist.linear.x == pytest.approx(3.0, abs=0.5)   # base_link faces east (yaw 0)

    # Below h_min: a 3 m/s descent from 15 m is turned into brake-and-climb near 10 m.
    n_min = int(h.last_status().get("guard_min_height", 0))
    z_low = math.inf
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        h.fly((0.0, 0.0, -3.0), 0.2)
        z_low = min(z_low, h.position()[2])
    assert z_low >= H_MIN - 1.0, z_low
    h.spin_until(lambda: int(h.last_status().get("guard_min_height", 0)) > n_min, 2.0, "min-height count")

    # Out of the geofence: 8 m/s east towards the fence at x = 40 (margin 5 m) stops inside.
    n_fence = int(h.last_status().get("guard_geofence", 0))
    x_max = -math.inf
    end = time.monotonic() + 8.0
    while time.monotonic() < end:
        h.fly((8.0, 0.0, 0.0), 0.2)
        x_max = max(x_max, h.position()[0])
    assert x_max < FENCE, x_max
    assert x_max > 15.0   # it did fly towards the fence
    h.spin_until(lambda: int(h.last_status().get("guard_geofence", 0)) > n_fence, 2.0, "geofence count")
    assert int(h.last_status()["guard_interventions"]) >= int(h.last_status()["guard_geofence"]) + n_min

    # A NaN setpoint is replaced by a hover (counted), and the bridge keeps going.
    h.fly((float("nan"), 0.0, 0.0), 0.5)
    h.spin_until(lambda: int(h.last_status().get("guard_nan_setpoint", 0)) > 0, 2.0, "NaN setpoint count")
    assert h.last_status()["in_control"] == "true"

    # The controller goes silent: the bridge stops streaming, the autopilot's failsafe holds.
    h.spin_until(lambda: h.last_status().get("streaming") == "false", 2.0, "stream stop")
    h.spin_until(lambda: h.last_status().get("mode") == "hold", 3.0, "autopilot failsafe to hold")
    h.spin_until(lambda: "failsafe" in h.last_status().get("suspended_reason", ""), 2.0, "bridge lets go")
    s = h.last_status()
    assert s["stream_stops"] == "1" and s["in_control"] == "false" and "failsafe" in s["suspended_reason"]
    assert h.status[-1].level == DiagnosticStatus.WARN
