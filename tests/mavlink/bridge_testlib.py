"""The bridge node in its own process against a MAVLink peer, driven over DDS: a test-side
ROS participant (publishes the scene and setpoints, records odometry and mavlink/status)
and the processes it spawns, whose logs it keeps."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from sar_interfaces.msg import RasterField, SearchArea
from sensor_msgs.msg import BatteryState, NavSatFix

from ros_testlib import RosSession
from wait_testlib import scaled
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


class Harness(RosSession):
    """The test's ROS participant and the processes it spawns (the bridge, MAVLink peers),
    which may exit on purpose (lost links): a failed wait shows all their logs."""

    def __init__(self, domain: int, port: int, tmp: Path):
        super().__init__(domain, "mavlink_bridge_test_driver")
        self.domain, self.port, self.tmp = domain, port, tmp
        self.odom: list[Odometry] = []
        self.status: list[DiagnosticStatus] = []
        self.fixes: list[NavSatFix] = []
        self.batteries: list[BatteryState] = []
        t = lambda rel: names.uav_topic(UAV, rel)  # noqa: E731
        self.node.create_subscription(Odometry, t(names.ODOMETRY), self.odom.append, qos.RELIABLE)
        self.node.create_subscription(DiagnosticStatus, t(names.MAVLINK_STATUS), self.status.append, qos.RELIABLE)
        self.node.create_subscription(NavSatFix, t(names.GPS_FIX), self.fixes.append, qos.RELIABLE)
        self.node.create_subscription(BatteryState, t(names.BATTERY), self.batteries.append, qos.RELIABLE)
        self.setpoint_pub = self.node.create_publisher(TwistStamped, t(names.SETPOINT), qos.RELIABLE)
        self.area_pub = self.node.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
        self.terrain_pub = self.node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
        self.procs: list[subprocess.Popen] = []
        self.log_paths: list[Path] = []

    def spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain))
        log = self.tmp / f"{name}.log"
        self.log_paths.append(log)
        proc = subprocess.Popen(args, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def log_text(self) -> str:
        return "\n".join(f"--- {p.name} ---\n{p.read_text()}" for p in self.log_paths if p.exists())

    logs = log_text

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

    def fly_until(self, predicate, timeout: float, what: str, velocity=(0.0, 0.0, 0.0), step: float = 0.2):
        """Play the controller (``velocity``, a hover by default) until ``predicate()``, checked
        every ``step`` wall s: a condition, not a fixed time, since a starved machine thins
        the setpoint stream. AssertionError with the last status and the logs after
        ``scaled(timeout)``."""
        deadline = time.monotonic() + scaled(timeout)
        while time.monotonic() < deadline:
            if predicate():
                return
            self.fly(velocity, step)
        raise AssertionError(f"timed out waiting for {what}; last status {self.last_status()}\n{self.log_text()}")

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
            super().close()


def scene(h: Harness):
    area = SearchArea()
    area.header.frame_id = names.MAP_FRAME
    area.anchor = anchor_to_msg(HOME)
    area.flight_area = polygon_to_msg(np.array([[-FENCE, -FENCE], [FENCE, -FENCE], [FENCE, FENCE], [-FENCE, FENCE]]))
    area.max_altitude = 60.0
    area.min_height_above_terrain = H_MIN
    h.area_pub.publish(area)
    grid = GridSpec(-100.0, -100.0, 5.0, 40, 40)
    h.terrain_pub.publish(raster_to_msg(grid, np.zeros(grid.shape), "elevation", "m", HOME, revision=1))
