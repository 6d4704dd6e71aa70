"""The controller node's bookkeeping, out of the node: the link watch (mpc_controller.link_loss)
and what controller/status says (mpc_controller.node_status), on a real simple controller."""
from __future__ import annotations

import numpy as np

from controller_testlib import flat, grid_for, straight_route
from mpc_controller import link_loss, node_status
from mpc_controller.controller import EPOCH_EPS, VehicleState
from mpc_controller.simple_controller import SimpleConfig, SimpleController
from sar_common.presets import uav_limits
from sar_common.safety import INTERVENTIONS, limits_from_search_area

TIMEOUT = 5.0


def watch(lockstep: bool = True, return_home: bool = True) -> link_loss.LinkWatch:
    policy = link_loss.LinkLossPolicy(link_loss.LinkLossSettings(timeout=TIMEOUT, return_home=return_home))
    return link_loss.LinkWatch(policy, lockstep, catch_up_s=10.0, epoch_eps=EPOCH_EPS)


# --- link watch -------------------------------------------------------------------------
def test_lockstep_link_is_lost_when_the_pending_odometry_waited_the_timeout():
    w = watch(lockstep=True)
    assert not w.timed_out(100.0, pending=True)  # nothing waits yet
    w.waiting_since = 100.0
    assert not w.timed_out(100.0 + TIMEOUT - 1e-3, pending=True)
    assert w.timed_out(100.0 + TIMEOUT, pending=True)
    assert not w.timed_out(100.0 + TIMEOUT, pending=False)  # answered meanwhile
    # routes keep coming but none covers the epoch: lockstep still times out
    w.on_route(1.0, 104.0)
    assert w.timed_out(100.0 + TIMEOUT, pending=True)


def test_free_running_link_is_lost_when_no_route_came_for_the_timeout():
    w = watch(lockstep=False)
    assert not w.timed_out(1e6, pending=True)  # no route ever: nothing to lose
    assert w.on_route(1.0, 100.0) == link_loss.FOLLOW
    assert not w.timed_out(100.0 + TIMEOUT - 1e-3, pending=False)
    assert w.timed_out(100.0 + TIMEOUT, pending=False)


def test_late_routes_keep_the_loss_and_a_newer_one_ends_it_with_a_catch_up():
    w = watch(lockstep=True)
    w.declare_lost(42.0, route_epoch=30.0)
    assert w.policy.lost and w.policy.lost_at == 42.0 and w.policy.losses == 1
    assert w.on_route(30.0, 200.0) == link_loss.STALE  # the held one, delivered late
    assert w.on_route(30.0 + EPOCH_EPS / 2, 200.0) == link_loss.STALE
    assert w.policy.lost
    assert w.on_route(31.0, 201.0) == link_loss.RESTORED
    assert not w.policy.lost and w.policy.phase == link_loss.NORMAL and w.waiting_since == 201.0
    # the planner catches up: no new loss for catch_up_s, then the timeout counts again
    assert not w.timed_out(201.0 + 9.9, pending=True)
    assert w.timed_out(201.0 + 10.0, pending=True)
    assert w.on_route(32.0, 212.0) == link_loss.FOLLOW


def test_home_route_is_given_once_per_return():
    w = watch(return_home=True)
    assert w.home_route(link_loss.RETURN_HOME, 5.0, 5.0) is None  # no home seen yet
    w.policy.see_position(1.0, 2.0)
    assert w.home_route(link_loss.HOLD, 50.0, 60.0) is None
    assert w.home_route(link_loss.RETURN_HOME, 50.0, 60.0) == ((50.0, 60.0), (1.0, 2.0))
    assert w.home_route(link_loss.RETURN_HOME, 40.0, 50.0) is None
    w.declare_lost(0.0, 0.0)
    w.on_route(1.0, 1.0)  # restored: a later loss returns home again
    assert w.home_route(link_loss.RETURN_HOME, 40.0, 50.0) == ((40.0, 50.0), (1.0, 2.0))


# --- status -----------------------------------------------------------------------------
def flying_controller() -> tuple[SimpleController, VehicleState]:
    c = SimpleController(uav_limits("matrice_210_v2"), SimpleConfig(goal_height=55.0, min_height=0.0))
    grid = grid_for()
    c.set_terrain(flat(grid))
    square = np.array([[-600.0, -600.0], [600.0, -600.0], [600.0, 600.0], [-600.0, 600.0]])
    c.set_safety(limits_from_search_area(square, 200.0, 35.0, (), 0.0))
    c.set_route(straight_route())
    return c, VehicleState(3.0, np.array([0.0, 0.0, 55.0]), np.zeros(3), 0.0)


def test_status_of_a_normal_step_a_guarded_step_and_a_hover():
    c, state = flying_controller()
    command = c.step(state, 0.1)
    assert node_status.level_and_message(command) == (node_status.OK, "simple")
    counters = node_status.StepCounters(steps=4, nan_odometry=1, errors=2, step_time=0.02)
    policy = link_loss.LinkLossPolicy(link_loss.LinkLossSettings())
    values = dict(node_status.status_values(3.0, command, c, counters, True, policy))
    assert values["stamp"] == "3.000" and values["mode"] == "simple" and values["steps"] == "4"
    assert values["nan_odometry"] == "1" and values["step_errors"] == "2" and values["step_time_mean_ms"] == "5.000"
    assert values["search_area"] == "yes" and values["link_phase"] == link_loss.NORMAL and values["link_losses"] == "0"
    assert values["min_height_above_terrain"] == "35.00"
    assert all(f"guard_{name}" in values for name in INTERVENTIONS)
    # 10 m under the minimum: the guard climbs, and the status warns
    low = VehicleState(3.1, np.array([0.0, 0.0, 25.0]), np.zeros(3), 0.0)
    guarded = c.step(low, 0.1)
    assert guarded.guard is not None and guarded.guard.intervened
    level, message = node_status.level_and_message(guarded)
    assert level == node_status.WARN and message == "simple"
    values = dict(node_status.status_values(3.1, guarded, c, counters, True, policy))
    assert int(values["guard_interventions"]) >= 1 and values["interventions_now"]
    level, message = node_status.level_and_message(c.hover("error"))
    assert level == node_status.ERROR and message.startswith("hover")


def test_status_without_terrain_has_no_guard_counters():
    c = SimpleController(uav_limits("matrice_210_v2"))
    command = c.hover("nan_odometry")
    values = dict(node_status.status_values(0.0, command, c, node_status.StepCounters(), False,
                                            link_loss.LinkLossPolicy(link_loss.LinkLossSettings())))
    assert values["search_area"] == "no" and values["steps"] == "0" and values["step_time_mean_ms"] == "0.000"
    assert values["guard_interventions"] == "0" and values["guard_checks"] == "0" and values["hovers"] == "1"
    assert values["solve_time_ms"] == "nan" and values["interventions_now"] == ""
    assert not any(f"guard_{name}" in values for name in INTERVENTIONS)
