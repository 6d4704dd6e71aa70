"""The rest of the graph, as far as sim_uav sees it: a flat latched terrain, an echo
controller answering each odometry with a setpoint, a recorder of clock/odom/captures,
and optionally a coverage acknowledgement. A peer for exercising the simulator node alone,
in its own process (``start_sim``): used by the sim tests and ``bench/sim_uav_steps.py``.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np
import yaml
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sar_interfaces.msg import CameraCapture, RasterField, SearchStatus, UavSearchStatus

from ament_index_python.packages import get_package_share_directory

from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.ros import qos
from sar_common.ros.conversions import raster_to_msg
from sim_uav.fast_wait import SubscriptionWaiter

NS = 1_000_000_000

# (uav_id, step index, odometry) -> (vx, vy, vz, yaw_rate) in ENU
Command = Callable[[str, int, Odometry], tuple[float, float, float, float]]


def stamp_ns(stamp: object) -> int:
    return stamp.sec * NS + stamp.nanosec


def default_command(uav_id: str, k: int, odom: Odometry) -> tuple[float, float, float, float]:
    """A deterministic, varied command: climb, then a changing horizontal velocity."""
    return (6.0 * math.cos(0.05 * k), 4.0 * math.sin(0.03 * k), 2.0 if k < 40 else 0.0, 0.3 * math.sin(0.1 * k))


class EchoPeer(Node):
    """Terrain publisher, echo controller and recorder in the calling process."""

    def __init__(self, uav_ids: list[str], ground: float = 100.0, command: Command = default_command,
                 answer_until: float = math.inf, ack: bool = False, context: object = None,
                 garbage_at: frozenset[int] = frozenset()) -> None:
        super().__init__("sim_test_peer", context=context, start_parameter_services=False)
        self.uav_ids = list(uav_ids)
        self.command = command
        self.answer_until_ns = answer_until * NS if math.isfinite(answer_until) else math.inf
        self.ack = ack
        self.garbage_at = garbage_at  # steps whose setpoint is preceded by bytes that are no TwistStamped
        self.clock: list[int] = []
        self.clock_wall: list[float] = []
        self.odom: dict[str, list[Odometry]] = {u: [] for u in uav_ids}
        self.captures: dict[str, list[CameraCapture]] = {u: [] for u in uav_ids}
        self.sent: dict[str, list[tuple[int, tuple]]] = {u: [] for u in uav_ids}
        self.acked: dict[str, int] = {u: 0 for u in uav_ids}
        self.terrain_pub = self.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
        grid = GridSpec(-500.0, -500.0, 10.0, 100, 100)
        self.terrain_pub.publish(raster_to_msg(grid, np.full(grid.shape, ground, np.float32), "elevation", "m",
                                               GeoAnchor(45.0, 14.0, 0.0)))
        self.status_pub = self.create_publisher(SearchStatus, names.SEARCH_STATUS, qos.RELIABLE)
        subs = [self.create_subscription(Clock, names.CLOCK, self._on_clock, qos.RELIABLE)]
        self.setpoint_pubs = {}
        for u in uav_ids:
            self.setpoint_pubs[u] = self.create_publisher(
                TwistStamped, names.uav_topic(u, names.SETPOINT), qos.RELIABLE)
            subs.append(self.create_subscription(
                Odometry, names.uav_topic(u, names.ODOMETRY), lambda m, u=u: self._on_odom(u, m), qos.RELIABLE))
            subs.append(self.create_subscription(
                CameraCapture, names.uav_topic(u, names.CAMERA_CAPTURE), lambda m, u=u: self._on_capture(u, m),
                qos.RELIABLE))
        self.waiter = SubscriptionWaiter(self, subs)

    def _on_clock(self, msg: Clock) -> None:
        self.clock.append(stamp_ns(msg.clock))
        self.clock_wall.append(time.monotonic())

    def _on_odom(self, uav: str, msg: Odometry) -> None:
        self.odom[uav].append(msg)
        t = stamp_ns(msg.header.stamp)
        if t > self.answer_until_ns:
            return
        k = len(self.odom[uav]) - 1
        pub = self.setpoint_pubs[uav]
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # discovery runs in DDS threads: wait until the sim's reader is matched
        cmd = self.command(uav, k, msg)
        out = TwistStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = names.MAP_FRAME
        out.twist.linear.x, out.twist.linear.y, out.twist.linear.z = cmd[0], cmd[1], cmd[2]
        out.twist.angular.z = cmd[3]
        self.sent[uav].append((t, cmd))
        if k in self.garbage_at:
            pub.publish(b"garbage")
        pub.publish(out)

    def _on_capture(self, uav: str, msg: CameraCapture) -> None:
        self.captures[uav].append(msg)
        if self.ack:
            self.send_ack(uav, len(self.captures[uav]))

    def send_ack(self, uav: str, images: int) -> None:
        self.acked[uav] = images
        status = SearchStatus()
        status.uavs = [UavSearchStatus(uav_id=u, images=self.acked[u]) for u in self.uav_ids]
        self.status_pub.publish(status)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.waiter.spin_once(min(remaining, 0.1))
        return True

    def close(self) -> None:
        self.waiter.close()
        self.destroy_node()


def start_sim(params: dict, domain_id: int, log_path: Path) -> subprocess.Popen:
    """sim_uav as a separate process (python -m sim_uav.sim_uav_node --ros-args --params-file ...)."""
    config = Path(get_package_share_directory("sim_uav")) / "config" / "sim_uav.yaml"
    defaults = yaml.safe_load(config.read_text())["sim_uav"]["ros__parameters"]
    defaults.update(params)
    handle = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, dir=log_path.parent)
    yaml.safe_dump({"sim_uav": {"ros__parameters": defaults}}, handle)
    handle.close()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
    log = open(log_path, "w")
    return subprocess.Popen(
        [sys.executable, "-m", "sim_uav.sim_uav_node", "--ros-args", "--params-file", handle.name],
        env=env, stdout=log, stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
