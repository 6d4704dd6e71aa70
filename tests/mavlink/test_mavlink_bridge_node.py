"""The bridge node with the simulator in the loop, as separate processes over DDS and UDP:
the bridge arms, takes off and enters OFFBOARD on the first setpoints; setpoints move the
simulated aircraft and odometry comes back in map; a setpoint below the minimum height or
out of the geofence is clamped and counted in mavlink/status, a NaN one replaced by a
hover; when the setpoints stop the bridge stops streaming and the autopilot holds. Without
auto_engage the operator's arm / take-off / engage / land services fly it."""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest
from bridge_testlib import FENCE, H_MIN, HOME, PARAMS, TAKEOFF, UAV, Harness, scene
from wait_testlib import scaled
from diagnostic_msgs.msg import DiagnosticStatus

from sar_common import names

pytestmark = pytest.mark.slow


@pytest.fixture
def harness(tmp_path, ros_domain):
    h = Harness(ros_domain, 14660, tmp_path)
    yield h
    h.close()


def test_bridge_flies_the_simulator_and_clamps_setpoints(harness):
    h = harness
    h.spawn("sim", [sys.executable, "-m", "sim_uav.px4_sim", "--listen", f"udpin:127.0.0.1:{h.port}",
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

    scene(h)
    h.spin_until(lambda: h.odom and h.last_status().get("anchor_source") == "search_area", 10.0, "odometry in map")
    o = h.odom[-1]
    assert o.header.frame_id == names.MAP_FRAME and o.child_frame_id == f"{UAV}/base_link"
    assert np.allclose(h.position(), 0.0, atol=0.05)            # on the ground at the home point
    h.spin_until(lambda: h.fixes and h.batteries, 5.0, "gps/fix and battery")
    assert h.fixes[-1].latitude == pytest.approx(HOME.latitude, abs=1e-6)
    assert h.fixes[-1].altitude == pytest.approx(HOME.altitude, abs=0.01)
    assert 0.0 < h.batteries[-1].percentage <= 1.0 and h.batteries[-1].voltage > 10.0

    # First setpoints: arm, take off to TAKEOFF, enter OFFBOARD.
    h.fly_until(lambda: h.last_status().get("in_control") == "true", 25.0, "the bridge in control")
    assert h.last_status().get("in_control") == "true", h.log_text()
    assert h.position()[2] == pytest.approx(TAKEOFF, abs=1.5)
    # it armed only after the pre-arm checks, the autopilot's own fence among them
    s = h.last_status()
    assert s["autopilot_fence"] == "verified" and s["prearm"] == "ok", s
    assert "autopilot geofence verified" in h.log_text()

    # Setpoints move the aircraft: 3 m/s east.
    x0 = h.position()[0]
    h.fly_until(lambda: h.position()[0] - x0 > 4.0, 30.0, "4 m east", velocity=(3.0, 0.0, 0.0), step=0.5)
    assert h.position()[0] - x0 > 4.0
    # ... at the commanded speed (base_link faces east, yaw 0). Waited for, not read after a
    # fixed second: on a starved machine the stream thins out and the autopilot brakes between.
    h.fly_until(lambda: abs(h.odom[-1].twist.twist.linear.x - 3.0) <= 0.5, 20.0, "the commanded speed",
                velocity=(3.0, 0.0, 0.0), step=0.3)
    assert h.odom[-1].twist.twist.linear.x == pytest.approx(3.0, abs=0.5)

    # Below h_min: a 3 m/s descent from 15 m is turned into brake-and-climb near 10 m. Flown
    # until the guard has stepped in and 2 s more (a starved machine thins the setpoint
    # stream, so the descent may take longer than its 2 s at full rate), never below h_min.
    n_min = int(h.last_status().get("guard_min_height", 0))
    z_low = math.inf
    deadline, end = time.monotonic() + 30.0, math.inf
    while time.monotonic() < min(deadline, end):
        h.fly((0.0, 0.0, -3.0), 0.2)
        z_low = min(z_low, h.position()[2])
        if end == math.inf and int(h.last_status().get("guard_min_height", 0)) > n_min:
            end = time.monotonic() + 2.0
    assert int(h.last_status().get("guard_min_height", 0)) > n_min, "the min-height guard never stepped in"
    assert z_low >= H_MIN - 1.0, z_low

    # Out of the geofence: 8 m/s east towards the fence at x = 40 (margin 5 m) stops inside,
    # flown until the fence guard has stepped in and 3 s more (bounded, as above).
    n_fence = int(h.last_status().get("guard_geofence", 0))
    x_max = -math.inf
    deadline, end = time.monotonic() + 40.0, math.inf
    while time.monotonic() < min(deadline, end):
        h.fly((8.0, 0.0, 0.0), 0.2)
        x_max = max(x_max, h.position()[0])
        if end == math.inf and int(h.last_status().get("guard_geofence", 0)) > n_fence:
            end = time.monotonic() + 3.0
    assert int(h.last_status().get("guard_geofence", 0)) > n_fence, "the geofence guard never stepped in"
    assert x_max < FENCE, x_max
    assert x_max > 15.0   # it did fly towards the fence
    assert int(h.last_status()["guard_interventions"]) >= int(h.last_status()["guard_geofence"]) + n_min

    # A NaN setpoint is replaced by a hover (counted), and the bridge keeps going.
    h.fly((float("nan"), 0.0, 0.0), 0.5)
    # (the waits below end as soon as their state shows; their bounds only allow a starved machine)
    # the controller goes on (hover) until the count shows
    h.fly_until(lambda: int(h.last_status().get("guard_nan_setpoint", 0)) > 0, 10.0, "the NaN setpoint count")
    assert int(h.last_status().get("guard_nan_setpoint", 0)) > 0, "NaN setpoint not counted"
    assert h.last_status()["in_control"] == "true"

    # The controller goes silent: the bridge stops streaming, the autopilot's failsafe holds.
    # (Counted from here: a test process starved for a while above may have paused the
    # stream already, which the bridge rightly counts too.)
    stops_before = int(h.last_status().get("stream_stops", 0))
    h.spin_until(lambda: h.last_status().get("streaming") == "false", 10.0, "stream stop")
    h.spin_until(lambda: h.last_status().get("mode") == "hold", 10.0, "autopilot failsafe to hold")
    h.spin_until(lambda: "failsafe" in h.last_status().get("suspended_reason", ""), 10.0, "bridge lets go")
    s = h.last_status()
    assert int(s["stream_stops"]) == stops_before + 1
    assert s["in_control"] == "false" and "failsafe" in s["suspended_reason"]
    assert h.status[-1].level == DiagnosticStatus.WARN


def _call(h, srv_type, name: str, request, timeout: float, while_waiting=None):
    """Call a bridge service; ``while_waiting`` (e.g. playing the controller) runs between spins."""
    client = h.node.create_client(srv_type, names.uav_topic(UAV, name))
    h.spin_until(client.service_is_ready, 10.0, f"service {name}")
    future = client.call_async(request)
    deadline = time.monotonic() + scaled(timeout)
    while not future.done() and time.monotonic() < deadline:
        if while_waiting is not None:
            while_waiting()
        else:
            h.executor.spin_once(timeout_sec=0.02)
    assert future.done(), f"{name}: no answer in {scaled(timeout)} s\n{h.log_text()}"
    return future.result()


def test_operator_services_without_auto_engage(tmp_path, ros_domain):
    """auto_engage off: setpoints alone do not arm; the operator's arm, take-off (the same
    state machine, take-off only) and engage services fly it; land lets go."""
    from std_srvs.srv import SetBool, Trigger

    h = Harness(ros_domain, 14670, tmp_path)
    try:
        h.spawn("sim", [sys.executable, "-m", "sim_uav.px4_sim", "--listen", f"udpin:127.0.0.1:{h.port}",
                        "--home", str(HOME.latitude), str(HOME.longitude), str(HOME.altitude),
                        "--param", "MPC_TKO_SPEED=4.0", "--duration", "120"])
        h.spawn("bridge", [sys.executable, "-m", "mavlink_bridge.bridge_node", "--ros-args", "--params-file",
                           str(PARAMS), "-p", f"uav_id:={UAV}", "-p", f"connection_url:=udpout:127.0.0.1:{h.port}",
                           "-p", f"takeoff_height:={TAKEOFF}", "-p", "heartbeat_period:=0.2",
                           "-p", "status_period:=0.2", "-p", "auto_engage:=false"])
        scene(h)
        h.spin_until(lambda: h.odom and h.last_status().get("home_known") == "true", 20.0, "odometry and home")
        h.fly((0.0, 0.0, 0.0), 1.0)
        assert h.last_status()["armed"] == "false" and h.last_status()["in_control"] == "false"

        assert _call(h, SetBool, names.SRV_MAVLINK_ARM, SetBool.Request(data=True), 10.0).success
        answer = _call(h, Trigger, names.SRV_MAVLINK_TAKEOFF, Trigger.Request(), 40.0)
        assert answer.success and answer.message == "took off", h.log_text()
        h.spin_until(lambda: h.position()[2] > 0.95 * TAKEOFF, 5.0, "take-off height in odometry")
        assert h.last_status()["in_control"] == "false"   # take-off only: no engage

        answer = _call(h, Trigger, names.SRV_MAVLINK_ENGAGE, Trigger.Request(), 20.0,
                       while_waiting=lambda: h.fly((0.0, 0.0, 0.0), 0.1))
        assert answer.success, h.log_text()
        h.spin_until(lambda: h.last_status().get("in_control") == "true", 5.0, "in control")

        assert _call(h, Trigger, names.SRV_MAVLINK_LAND, Trigger.Request(), 10.0).success
        h.spin_until(lambda: h.last_status().get("mode") == "land", 5.0, "landing")
        assert h.last_status()["launch_failures"] == "0"
    finally:
        h.close()
