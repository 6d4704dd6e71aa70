"""The controller nodes as separate processes in namespace /uav0, driven by this test: terrain,
search area, routes and odometry in; setpoints stamped with the odometry stamp out, only
once a route of the right planning epoch is held (lockstep), hover on NaN odometry, bytes that
are no odometry reported and ignored."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path as FsPath

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from sar_interfaces.msg import RasterField, SearchArea

from ros_testlib import RosSession
from sar_common import names
from sar_common.geodesy import PAPER_HOME
from sar_common.grid import GridSpec
from sar_common.presets import uav_limits
from sar_common.ros import qos
from sar_common.ros.conversions import polygon_to_msg, raster_to_msg, seconds_to_time, time_to_seconds

PKG = FsPath(__file__).resolve().parents[2] / "src" / "mpc_controller"
NS = "/uav0"


def start(module: str, config: str, domain: int, *extra: str) -> subprocess.Popen:
    """The node as its own process; its output goes to a file that :func:`log` reads while it runs."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={NS}",
           "--params-file", str(PKG / "config" / config), *extra]
    output = tempfile.NamedTemporaryFile("w+", prefix="controller_", suffix=".log", delete=False)  # noqa: SIM115
    with output:
        proc = subprocess.Popen(cmd, env=env, stdout=output, stderr=subprocess.STDOUT, start_new_session=True)
    proc.log_path = FsPath(output.name)
    return proc


def log(proc: subprocess.Popen) -> str:
    return proc.log_path.read_text(errors="replace")


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    text = log(proc)
    proc.log_path.unlink(missing_ok=True)
    return text


def odometry(t: float, x: float, z: float, speed: float, nan: bool = False) -> Odometry:
    msg = Odometry()
    msg.header.stamp = seconds_to_time(t)
    msg.header.frame_id = names.MAP_FRAME
    msg.child_frame_id = "uav0/base_link"
    msg.pose.pose.position.x = float("nan") if nan else x
    msg.pose.pose.position.z = z
    msg.pose.pose.orientation.w = 1.0          # yaw 0: body x = east
    msg.twist.twist.linear.x = speed            # body frame (REP-105)
    return msg


def route(epoch: float, x0: float) -> Path:
    path = Path()
    path.header.stamp = seconds_to_time(epoch)
    path.header.frame_id = names.MAP_FRAME
    for k in range(80):
        ps = PoseStamped()
        ps.header.frame_id = names.MAP_FRAME
        ps.header.stamp = seconds_to_time(epoch + 0.5 * k)
        ps.pose.position.x = x0 + 5.0 * k
        ps.pose.orientation.w = 1.0
        path.poses.append(ps)
    return path


class Harness(RosSession):
    def __init__(self, domain: int) -> None:
        super().__init__(domain, "controller_node_test")
        n = self.node
        self.terrain_pub = n.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
        self.area_pub = n.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
        self.route_pub = n.create_publisher(Path, NS + "/" + names.REFERENCE_ROUTE, qos.LATEST)
        self.odom_pub = n.create_publisher(Odometry, NS + "/" + names.ODOMETRY, qos.ODOMETRY)
        self.setpoints: list[TwistStamped] = []
        self.statuses: list[DiagnosticStatus] = []
        n.create_subscription(TwistStamped, NS + "/" + names.SETPOINT, self.setpoints.append, qos.RELIABLE)
        n.create_subscription(DiagnosticStatus, NS + "/" + names.CONTROLLER_STATUS, self.statuses.append, qos.RELIABLE)

    def publish_world(self) -> None:
        """Flat terrain at 5 m and a square search area (min height 40 m, ceiling 500 m)."""
        grid = GridSpec(-1000.0, -1000.0, 10.0, 200, 200)
        self.terrain_pub.publish(raster_to_msg(grid, np.full(grid.shape, 5.0), "elevation", "m", PAPER_HOME))
        area = SearchArea()
        area.flight_area = polygon_to_msg(np.array([[-900.0, -900.0], [900.0, -900.0], [900.0, 900.0], [-900.0, 900.0]]))
        area.max_altitude = 500.0
        area.min_height_above_terrain = 40.0
        self.area_pub.publish(area)

    def setpoint_at(self, t: float) -> TwistStamped | None:
        for msg in self.setpoints:
            if abs(time_to_seconds(msg.header.stamp) - t) < 1e-9:
                return msg
        return None


@pytest.mark.parametrize("module,config", [
    ("mpc_controller.mpc_controller_node", "mpc_controller.yaml"),
    ("mpc_controller.simple_controller_node", "simple_controller.yaml"),
])
def test_node_answers_odometry_in_lockstep(module, config, ros_domain):
    domain = ros_domain
    limits = uav_limits("matrice_210_v2")
    proc = start(module, config, domain)
    h = Harness(domain)
    try:
        h.publish_world()
        assert h.poll_until(lambda: h.odom_pub.get_subscription_count() > 0 and
                            h.route_pub.get_subscription_count() > 0, 60.0), stop(proc)
        # Epoch 0: route then odometry -> a setpoint stamped exactly t = 0.
        h.route_pub.publish(route(0.0, 0.0))
        h.odom_pub.publish(odometry(0.0, 0.0, 60.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(0.0) is not None, 30.0), stop(proc)
        sp = h.setpoint_at(0.0)
        assert sp.header.frame_id == names.MAP_FRAME
        v = np.array([sp.twist.linear.x, sp.twist.linear.y, sp.twist.linear.z])
        assert np.all(np.isfinite(v)) and math.isfinite(sp.twist.angular.z)
        assert 4.0 < v[0] <= limits.horizontal_speed_max and abs(v[1]) < 0.5   # east, along the route
        assert limits.vertical_speed_min <= v[2] <= limits.vertical_speed_max
        # A later step of the same epoch is answered at once.
        h.odom_pub.publish(odometry(0.1, 0.5, 60.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(0.1) is not None, 10.0), stop(proc)
        # Epoch 1 without its route (bytes that are no Path do not count): no answer (the node waits) ...
        h.odom_pub.publish(odometry(1.0, 5.0, 60.0, 5.0))
        h.route_pub.publish(b"\x00\x01\x00\x00not a path")
        assert h.poll_until(lambda: "ignoring route (1 so far)" in log(proc), 30.0), stop(proc)
        h.spin_for(1.0)
        assert h.setpoint_at(1.0) is None
        # ... until the epoch-1 route arrives.
        h.route_pub.publish(route(1.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(1.0) is not None, 10.0), stop(proc)
        # NaN odometry: a hover setpoint (never NaN), at once.
        h.odom_pub.publish(odometry(1.1, 0.0, 60.0, 5.0, nan=True))
        assert h.poll_until(lambda: h.setpoint_at(1.1) is not None, 10.0), stop(proc)
        hover = h.setpoint_at(1.1)
        assert [hover.twist.linear.x, hover.twist.linear.y, hover.twist.linear.z, hover.twist.angular.z] == [0.0] * 4
        # Bytes that are no Odometry (the node reads raw): an error, counted; the next one is answered.
        h.odom_pub.publish(b"\x00\x01\x00\x00not an odometry")
        h.odom_pub.publish(odometry(1.2, 0.5, 60.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(1.2) is not None, 10.0), stop(proc)
        # Status: solver and guard counters, the search area's higher minimum height in force.
        assert h.poll_until(lambda: any(s.values and dict((kv.key, kv.value) for kv in s.values).get("nan_odometry") == "1"
                                        for s in h.statuses), 10.0)
        assert h.poll_until(lambda: any(dict((kv.key, kv.value) for kv in s.values).get("undecodable_odometry") == "1"
                                        for s in h.statuses), 10.0)
        # (the bytes sent as a route before epoch 1's: counted, and they did not count as one)
        assert h.poll_until(lambda: any(dict((kv.key, kv.value) for kv in s.values).get("ignored_routes") == "1"
                                        for s in h.statuses), 10.0)
        last = {kv.key: kv.value for kv in h.statuses[-1].values}
        assert h.statuses[-1].hardware_id == "uav0"
        assert h.statuses[-1].name.startswith(NS + "/")
        for key in ("solves", "fallbacks", "guard_interventions", "solve_time_ms", "solver_status", "mode"):
            assert key in last
        assert float(last["min_height_above_terrain"]) == pytest.approx(40.0)
        if module.endswith("mpc_controller_node"):
            # Solved at t = 0 (first); once more at t = 1.0 (replan_period 1 s), or at t = 0.1
            # when the latched search area arrives after the first solve (new limits), which of
            # the two depends on DDS delivery order, not on the controller; and at t = 1.2, the
            # first step after the hover (the plan in hand was not flown).
            replans = {why: int(n) for why, n in (kv.split(":") for kv in last["replans"].split(","))}
            assert int(last["solves"]) == 3 == sum(replans.values()) and last["solver_status"] == "optimal"
            assert replans.get("first") == 1 and replans.get("inputs", 0) >= 1, replans
            assert set(replans) <= {"first", "period", "inputs"}, replans
            assert float(last["solve_time_mean_ms"]) > 0 and float(last["solve_cpu_mean_ms"]) > 0
        assert proc.poll() is None, stop(proc)  # still running
    finally:
        h.close()
        output = stop(proc)
    assert "Traceback" not in output, output
    assert re.search(r"ignoring odometry \(1 so far\): \d+ bytes are no nav_msgs/msg/Odometry", output), output
    assert re.search(r"ignoring route \(1 so far\): \d+ bytes are no nav_msgs/msg/Path", output), output


def test_node_refuses_a_bad_parameter_and_exits():
    proc = start("mpc_controller.mpc_controller_node", "mpc_controller.yaml", 54, "-p", "uav_preset:=no_such_uav")
    try:
        code = proc.wait(timeout=60)
    finally:
        output = stop(proc)
    from sar_common.ros.node_main import EXIT_BAD_PARAMETER

    assert code == EXIT_BAD_PARAMETER
    assert "uav_preset" in output and "no_such_uav" in output


def test_lockstep_gate_waits_for_the_covering_epoch():
    from mpc_controller.controller import LockstepGate, planning_epoch

    assert planning_epoch(2.0, 1.0) == 2.0 and planning_epoch(2.95, 1.0) == 2.0
    assert planning_epoch(2.9999999999, 1.0) == 3.0  # stamps within 1 ns of a boundary belong to it
    gate = LockstepGate(1.0)
    gate.offer(0.0, "odom0")
    assert gate.ready() is None                   # no route yet
    gate.set_route_epoch(0.0)
    assert gate.ready() == (0.0, "odom0")
    assert gate.ready() is None                   # answered once
    gate.offer(1.0, "odom1")
    assert gate.ready() is None                   # epoch 1 needs the epoch-1 route
    gate.set_route_epoch(0.0)
    assert gate.ready() is None
    gate.set_route_epoch(1.0)
    assert gate.ready(extra_condition=False) is None  # e.g. no terrain yet
    assert gate.ready() == (1.0, "odom1")
    gate.offer(1.1, "a")
    gate.offer(1.2, "b")                          # the newer odometry replaces the older
    assert gate.ready() == (1.2, "b")
    with pytest.raises(ValueError):
        LockstepGate(0.0)


def test_free_running_gate_answers_every_odometry_with_the_latest_route():
    from mpc_controller.controller import LockstepGate

    gate = LockstepGate(1.0, lockstep=False)
    gate.offer(5.3, "odom")
    assert gate.ready() is None                   # no route at all: nothing to fly
    gate.set_route_epoch(2.0)                     # an old epoch does not matter when free running
    assert gate.ready() == (5.3, "odom")
    gate.offer(17.9, "later")
    assert gate.ready(extra_condition=False) is None  # e.g. no terrain yet
    assert gate.ready() == (17.9, "later")
    assert LockstepGate(1.0).lockstep               # lockstep stays the default


def test_free_running_node_answers_odometry_at_once(ros_domain):
    """lockstep false (wall time, MAVLink bridge): odometry far past the route's epoch is
    answered at once with the latest route; the lockstep node would wait for its epoch."""
    domain = ros_domain
    proc = start("mpc_controller.simple_controller_node", "simple_controller.yaml", domain, "-p", "lockstep:=false",
                 "-p", "use_sim_time:=false")
    h = Harness(domain)
    try:
        h.publish_world()
        assert h.poll_until(lambda: h.odom_pub.get_subscription_count() > 0 and
                            h.route_pub.get_subscription_count() > 0, 60.0), stop(proc)
        # No route yet: no answer.
        h.odom_pub.publish(odometry(1000.0, 0.0, 60.0, 5.0))
        h.spin_for(1.0)
        assert h.setpoint_at(1000.0) is None
        # A route of epoch 0 answers odometry stamped 1000.3 s, 1007.55 s, ... at once.
        h.route_pub.publish(route(0.0, 0.0))
        h.spin_for(0.5)
        for t in (1000.3, 1007.55, 1031.0):
            h.odom_pub.publish(odometry(t, 0.0, 60.0, 5.0))
            assert h.poll_until(lambda: h.setpoint_at(t) is not None, 10.0), stop(proc)
            sp = h.setpoint_at(t)
            assert sp.twist.linear.x > 4.0 and abs(sp.twist.linear.y) < 0.5  # east, along the route
        # A new route (heading north) is used at once for the next odometry.
        north = route(3.0, 0.0)
        for k, ps in enumerate(north.poses):
            ps.pose.position.x, ps.pose.position.y = 0.0, 5.0 * k
            ps.pose.orientation.z, ps.pose.orientation.w = math.sin(math.pi / 4), math.cos(math.pi / 4)
        h.route_pub.publish(north)
        h.spin_for(0.5)
        h.odom_pub.publish(odometry(1031.1, 0.0, 60.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(1031.1) is not None, 10.0), stop(proc)
        sp = h.setpoint_at(1031.1)
        before = h.setpoint_at(1031.0)
        assert abs(before.twist.angular.z) < 0.1 and sp.twist.angular.z > 0.5, f"not turning north: {sp.twist}"
        assert proc.poll() is None, stop(proc)
    finally:
        h.close()
        output = stop(proc)
    assert "Traceback" not in output, output
    assert "free running" in output
