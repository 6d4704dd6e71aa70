"""The MPC controller node when the planner's routes stop (the radio link to the ground is
down): it keeps the last route, then holds (guarded), then returns home and holds there;
a route planned after the one held ends it. A separate process over DDS, driven by this test."""
from __future__ import annotations

import math

import numpy as np
import pytest

from test_controller_node import Harness, log, odometry, route, start, stop


def _phase(h: Harness) -> str | None:
    for status in reversed(h.statuses):
        values = {kv.key: kv.value for kv in status.values}
        if "link_phase" in values:
            return values["link_phase"]
    return None


def _status_stamped(h: Harness, t: float) -> bool:
    for status in reversed(h.statuses):
        values = {kv.key: kv.value for kv in status.values}
        if "stamp" in values and abs(float(values["stamp"]) - t) < 1e-6:
            return True
    return False


def _velocity(h: Harness, t: float) -> np.ndarray:
    sp = h.setpoint_at(t)
    return np.array([sp.twist.linear.x, sp.twist.linear.y, sp.twist.linear.z])


@pytest.mark.timeout(300)
def test_routes_stop_keep_route_hold_return_home_hold(ros_domain: int) -> None:
    proc = start("mpc_controller.mpc_controller_node", "mpc_controller.yaml", ros_domain,
                 "-p", "link_loss_timeout:=1.0", "-p", "link_keep_route_time:=1.0", "-p", "link_hold_time:=1.0",
                 "-p", "link_return_home:=true", "-p", "link_home_radius:=15.0", "-p", "status_every_n_steps:=1")
    h = Harness(ros_domain)
    try:
        h.publish_world()
        assert h.poll_until(lambda: h.odom_pub.get_subscription_count() > 0 and
                            h.route_pub.get_subscription_count() > 0, 60.0), stop(proc)
        h.route_pub.publish(route(0.0, 0.0))
        assert h.poll_until(lambda: h.route_pub.get_subscription_count() > 0, 10.0)

        def answer(t: float, x: float, z: float = 60.0, speed: float = 5.0, timeout: float = 30.0) -> np.ndarray:
            h.odom_pub.publish(odometry(t, x, z, speed))
            assert h.poll_until(lambda: h.setpoint_at(t) is not None, timeout), (t, stop(proc))
            assert h.poll_until(lambda: _status_stamped(h, t), 10.0), t  # the status of this step
            return _velocity(h, t)

        v = answer(0.0, 0.0)  # home: the first position
        assert v[0] > 4.0 and _phase(h) == "normal"
        # Epoch 1 without its route: the link counts as lost after 1 wall s; the last route is flown on.
        v = answer(1.0, 200.0)
        assert v[0] > 4.0 and abs(v[1]) < 0.5 and _phase(h) == "link_keep_route"
        v = answer(1.5, 205.0)  # answered at once now
        assert v[0] > 4.0 and _phase(h) == "link_keep_route"
        # Then hold: zero horizontal velocity; below the minimum height the guard climbs.
        v = answer(2.2, 210.0)
        assert _phase(h) == "link_hold" and math.hypot(v[0], v[1]) < 1e-9 and abs(v[2]) < 1e-9
        v = answer(2.4, 210.0, z=30.0, speed=0.0)
        assert _phase(h) == "link_hold" and math.hypot(v[0], v[1]) < 1e-9 and v[2] > 0.0
        # Then home (west, towards x = 0): facing east, it turns around first; within 15 m of
        # home it holds there.
        v = answer(3.5, 210.0, speed=0.0)
        assert _phase(h) == "link_return_home" and abs(h.setpoint_at(3.5).twist.angular.z) > 0.1
        assert math.hypot(v[0], v[1]) < 2.0
        v = answer(4.0, 10.0, speed=0.0)
        assert _phase(h) == "link_hold_home" and math.hypot(v[0], v[1]) < 1e-9
        # The route held before the loss, delivered again late: still lost, answered at once.
        h.route_pub.publish(route(0.0, 0.0))
        v = answer(4.05, 10.0, speed=0.0)
        assert _phase(h) == "link_hold_home" and math.hypot(v[0], v[1]) < 1e-9
        # A route planned after the loss, though behind the aircraft (epoch 3 at t = 4.1): the link is
        # back, and in lockstep again the odometry of epoch 4 waits for the planner to catch up.
        h.route_pub.publish(route(3.0, 10.0))
        # (the test waits for the node's log lines as they come, not for time)
        assert h.poll_until(lambda: log(proc).count("link to the planner restored") == 1, 30.0), stop(proc)
        # (the odometry waits for the covering route: link_catch_up_time, 10 s, before a new loss)
        h.route_pub.publish(route(4.0, 10.0))
        v = answer(4.1, 10.5)
        assert _phase(h) == "normal" and v[0] > 0.0
        last = {kv.key: kv.value for kv in h.statuses[-1].values}
        assert last["link_losses"] == "1"
        assert proc.poll() is None
    finally:
        h.close()
        text = stop(proc)
    assert "Traceback" not in text, text
    assert "link lost (#1)" in text and "link lost (#2)" not in text and text.count("link to the planner restored") == 1


@pytest.mark.timeout(120)
def test_link_loss_is_off_by_default_the_node_waits(ros_domain: int) -> None:
    """On one host (link_loss_timeout 0) a missing route is waited for, never flown around."""
    proc = start("mpc_controller.mpc_controller_node", "mpc_controller.yaml", ros_domain)
    h = Harness(ros_domain)
    try:
        h.publish_world()  # (without the search area the node answers nothing: no limits, no setpoint)
        assert h.poll_until(lambda: h.odom_pub.get_subscription_count() > 0 and
                            h.route_pub.get_subscription_count() > 0, 60.0), stop(proc)
        h.route_pub.publish(route(0.0, 0.0))
        h.odom_pub.publish(odometry(0.0, 0.0, 60.0, 5.0))
        assert h.poll_until(lambda: h.setpoint_at(0.0) is not None, 30.0), stop(proc)
        h.odom_pub.publish(odometry(1.0, 5.0, 60.0, 5.0))
        h.spin_for(3.0)
        assert h.setpoint_at(1.0) is None
    finally:
        h.close()
        output = stop(proc)
    assert "link lost" not in output
