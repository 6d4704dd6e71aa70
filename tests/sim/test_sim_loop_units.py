"""sim_uav's loop bookkeeping without ROS (sim_uav.loop, sim_uav.lockstep_waits): whom the
first step waits for, what a setpoint's outcome means, the phase and run figures, the
startup waits and the ground link's restoration, on a real SimWorld and a scripted waiter."""
from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from sar_common.presets import camera_spec
from sar_common.rate_limit import LOG_FIRST
from sim_uav import people as people_model
from sim_uav import world as w
from sim_uav.camera_render import scaled_spec
from sim_uav.lockstep_waits import LockstepWaits
from sim_uav.loop import (GroundLink, LoopConfig, Pace, PhaseTimes, RunStats, UavEndpoints, missing_peers,
                          pose_due, pose_period_ns, setpoint_report, start_line)

from test_sim_world import GRID, GROUND, make_world, package_defaults
from log_testlib import RecordingLog


def endpoints(uav_id: str, matched: bool = True, images: bool = False) -> UavEndpoints:
    return UavEndpoints(uav_id, matched, f"/{uav_id}/odom", f"/{uav_id}/pose", f"/{uav_id}/camera/capture",
                        f"/{uav_id}/camera/image_raw" if images else None)


class ScriptedWaiter:
    """A SubscriptionWaiter stand-in: each spin_once runs the next scripted delivery (a
    callable standing for a message's callback) and records the timeout it was given."""

    def __init__(self, deliveries: list | None = None) -> None:
        self.deliveries = list(deliveries or [])
        self.timeouts: list[float] = []

    def spin_once(self, timeout: float) -> int:
        self.timeouts.append(timeout)
        if self.deliveries:
            self.deliveries.pop(0)()
            return 1
        return 0

    def drain(self) -> int:
        return self.spin_once(0.0)


def waits_for(world: w.SimWorld, waiter: ScriptedWaiter, timeout: float = 5.0,
              link: GroundLink | None = None, event_readers=lambda: 0) -> tuple[LockstepWaits, RecordingLog, list]:
    log, events = RecordingLog(), []
    waits = LockstepWaits(world, waiter, link or GroundLink(0.0, 1.0), timeout, log,
                          lambda name, **fields: events.append((name, fields)), event_readers)
    return waits, log, events


# --------------------------------------------------------------------------- missing_peers
def test_missing_peers_names_each_absent_party():
    config = LoopConfig(wait_for_odometry_readers="controller", wait_for_pose_readers="planner",
                        wait_for_recorder="rec", wait_for_image_subscriber="detector", publish_images=True)
    readers = {("planner", "/uav0/pose"), ("controller", "/uav0/odom"), ("planner", "/uav1/odom"),
               ("rec", "/clock"), ("rec", "/uav0/odom"), ("rec", "/uav0/pose"), ("rec", "/uav0/camera/capture"),
               ("rec", "/uav1/odom"), ("rec", "/uav1/pose"), ("detector", "/uav0/camera/image_raw")}
    uavs = [endpoints("uav0", images=True), endpoints("uav1", matched=False, images=True)]
    missing = missing_peers(config, uavs, "/clock", "/search/status", False, lambda n, t: (n, t) in readers)
    assert missing == ["controller of uav1", "controller on /uav1/odom", "planner on /uav1/pose",
                       "coverage node (/search/status publisher)", "detector of uav1",
                       "rec on /uav1/camera/capture", "rec on /search/status"]
    readers |= {("controller", "/uav1/odom"), ("planner", "/uav1/pose"), ("detector", "/uav1/camera/image_raw"),
                ("rec", "/uav1/camera/capture"), ("rec", "/search/status")}
    uavs[1] = endpoints("uav1", images=True)
    assert missing_peers(config, uavs, "/clock", "/search/status", True, lambda n, t: (n, t) in readers) == []


def test_missing_peers_waits_for_each_detections_publisher_only_with_wait_for_detections():
    uavs = [endpoints("uav0", images=True), replace(endpoints("uav1", images=True), detector_matched=False)]
    always = lambda n, t: True  # noqa: E731
    waiting = LoopConfig(publish_images=True, wait_for_detections=True)
    assert missing_peers(waiting, uavs, "/clock", "/search/status", True, always) == ["detections publisher of uav1"]
    for config in (LoopConfig(publish_images=True), LoopConfig(wait_for_detections=True)):  # off; images off
        assert missing_peers(config, uavs, "/clock", "/search/status", True, always) == []


def test_missing_peers_without_ack_images_or_names_waits_for_the_controllers_only():
    config = LoopConfig(wait_for_coverage_ack=False, wait_for_image_subscriber="detector")  # images off
    never = lambda n, t: False  # noqa: E731
    assert missing_peers(config, [endpoints("uav0")], "/clock", "/search/status", False, never) == []
    assert missing_peers(config, [endpoints("uav0", matched=False)], "/clock", "/search/status", False,
                         never) == ["controller of uav0"]
    # without the coverage acknowledgement the recorder need not record the status
    recorded = missing_peers(replace(config, wait_for_recorder="rec"), [endpoints("uav0")], "/clock",
                             "/search/status", False, never)
    assert recorded == ["rec on /clock", "rec on /uav0/odom", "rec on /uav0/pose", "rec on /uav0/camera/capture"]


def test_odometry_readers_and_taken_camera():
    assert LoopConfig(wait_for_odometry_readers=" a, ,b ").odometry_readers == ["a", "b"]
    assert LoopConfig(wait_for_pose_readers="planner").pose_readers == ["planner"]
    preset = camera_spec("zenmuse_x5s")
    assert LoopConfig().taken_camera(preset) is preset
    taken = LoopConfig(publish_images=True, image_downscale=8.0).taken_camera(preset)
    assert taken == scaled_spec(preset, 8.0) and taken.image_width < preset.image_width
    assert taken.horizontal_fov == preset.horizontal_fov


# --------------------------------------------------------------------------- setpoints
def test_setpoint_report_for_every_outcome():
    world = make_world(uav_ids=["uav0"])
    v = world.vehicles[0]
    now = world.now_ns
    assert setpoint_report(world.accept_setpoint(v, now, 1.0, 0.0, 0.0, 0.0), v, now, now, "") == (True, None)
    # a stale one is ignored silently; a future one is ignored and reported once
    world.advance()
    now = world.now_ns
    assert setpoint_report(world.accept_setpoint(v, 0, 1.0, 0.0, 0.0, 0.0), v, 0, now, "") == (False, None)
    ahead = now + 5 * world.dt_ns
    answered, error = setpoint_report(world.accept_setpoint(v, ahead, 1.0, 0.0, 0.0, 0.0), v, ahead, now, "")
    assert not answered and error.startswith("uav0: setpoint stamped 0.600 s is ahead of the sim (0.100 s)")
    assert setpoint_report(world.accept_setpoint(v, ahead, 1.0, 0.0, 0.0, 0.0), v, ahead, now, "") == (False, None)
    answered, error = setpoint_report(world.accept_setpoint(v, now, 1.0, 0.0, 0.0, 0.0, "odom"), v, now, now, "odom")
    assert answered and error == ("uav0: setpoint in frame 'odom' (expected 'map' or 'uav0/base_link'): "
                                  "flying hover (1 so far)")
    answered, error = setpoint_report(world.accept_setpoint(v, now, math.nan, 0.0, 0.0, 0.0), v, now, now, "")
    assert answered and error == "uav0: non-finite setpoint at t=0.100 s: flying hover (1 so far)"
    # repeats are rate-limited (sar_common.rate_limit.should_log) but still answer the step
    for _ in range(LOG_FIRST):
        world.accept_setpoint(v, now, math.nan, 0.0, 0.0, 0.0)
    assert v.rejected_setpoints == LOG_FIRST + 1
    assert setpoint_report(w.NON_FINITE, v, now, now, "") == (True, None)


def test_start_line_and_zone_tally():
    world = make_world(uav_ids=["uav0"], start_height=40.0)
    line = start_line(world.vehicles[0])
    assert line.startswith("uav0 (") and line.endswith(f"starts at (0.0, 0.0, {GROUND + 40.0:.1f})")
    placed = world.place_people([people_model.ZoneSpec("A", np.array([[0, 0], [100, 0], [100, 100]], float), 3.0),
                                 people_model.ZoneSpec("B", np.array([[0, 0], [-100, 0], [-100, -100]], float), 1.0)])
    tally = people_model.zone_tally(placed)
    c = world.config
    assert tally == {"A": people_model.zone_counts([3.0, 1.0], c.people_total)[0],
                     "B": people_model.zone_counts([3.0, 1.0], c.people_total)[1], "home": c.people_operators}
    assert list(tally) == ["A", "B", "home"] and sum(tally.values()) == len(placed)


# --------------------------------------------------------------------------- figures
def test_phase_times_are_means_per_step():
    phases = PhaseTimes()
    assert phases.means(0) == {"work": 0.0, "wait_ack": 0.0, "wait_setpoints": 0.0, "wait_detections": 0.0}
    phases.add(0.3, 0.1, 0.0)
    phases.add(0.1, 0.3, 0.2, 0.4)
    assert phases.means(2) == pytest.approx({"work": 0.2, "wait_ack": 0.1, "wait_setpoints": 0.2,
                                             "wait_detections": 0.2})


def test_run_stats_progress_every_period_and_summary_the_tests_parse():
    stats = RunStats(wall=100.0, blocked=5.0, cpu=2.0)
    calls = []
    counters = lambda: calls.append(1) or {"uav0": {"captures": 3}}  # noqa: E731
    assert stats.progress(129.9, 50 * w.NS, w.NS // 10, 299, counters) is None and not calls
    line = stats.progress(130.0, 60 * w.NS, w.NS // 10, 600, counters)
    assert line == "t=60.0 s, 20 steps/s (x2 real time), counters {'uav0': {'captures': 3}}"
    assert stats.progress(159.0, 61 * w.NS, w.NS // 10, 700, counters) is None  # the period restarts at 130
    assert stats.progress(160.0, 62 * w.NS, w.NS // 10, 1200, counters).startswith("t=62.0 s, 20 steps/s")
    summary = stats.summary(110.0, 7.0, 3.0, 1000, {"uav0": {"captures": 3}})
    assert summary.startswith("max_sim_time reached: 1000 steps in 10.00 s wall (100 steps/s, "
                              "sim's own work 8000 us/step, process CPU 1000 us/step)")
    match = re.search(r"max_sim_time reached: .*counters (\{.*\})", summary)
    assert match and match.group(1) == "{'uav0': {'captures': 3}}"
    assert "0 steps in" in RunStats(0.0, 0.0, 0.0).summary(0.0, 0.0, 0.0, 0, {})  # no division by zero


# --------------------------------------------------------------------------- startup waits
def test_wait_for_terrain_spins_until_it_is_set():
    world = w.SimWorld.from_parameters({**package_defaults(), "uav_ids": ["uav0"]})
    assert not world.has_terrain
    waiter = ScriptedWaiter([lambda: None, lambda: world.set_terrain(GRID, np.full(GRID.shape, GROUND))])
    waits, log, _ = waits_for(world, waiter)
    waits.wait_for_terrain()
    assert world.has_terrain and len(waiter.timeouts) == 2 and log.lines == []


def test_spin_while_stops_when_the_condition_ends_or_at_the_timeout():
    world = make_world(uav_ids=["uav0"])
    seen = []
    waiter = ScriptedWaiter([lambda: seen.append(1), lambda: seen.append(2)])
    waits, _, _ = waits_for(world, waiter)
    assert waits.spin_while(lambda: len(seen) < 2, timeout=30.0) is False and seen == [1, 2]
    assert waits.spin_while(lambda: True, timeout=0.05) is True
    assert all(0.0 <= t <= 0.5 for t in waiter.timeouts)


def test_wait_for_peers_returns_once_all_came_or_what_is_still_missing():
    world = make_world(uav_ids=["uav0"])
    present: set[str] = set()
    waiter = ScriptedWaiter([lambda: present.add("controller"), lambda: present.add("recorder")])
    waits, _, _ = waits_for(world, waiter)
    missing = lambda: [p for p in ("controller", "recorder") if p not in present]  # noqa: E731
    assert waits.wait_for_peers(missing, timeout=30.0, settle=0.01) == []
    assert waiter.timeouts[:2] == [0.05, 0.05]
    assert waits.wait_for_peers(lambda: ["coverage node"], timeout=0.05, settle=0.01) == ["coverage node"]


def test_pace_free_brakes_only_the_silent_vehicles():
    world = make_world(uav_ids=["uav0", "uav1"], lockstep=False)
    a, b = world.vehicles
    for _ in range(30):  # both up to speed: the braking starts from the current velocity
        for v in (a, b):
            world.accept_setpoint(v, world.now_ns, 4.0, 0.0, 0.0, 0.0)
        world.advance()
    assert b.state.vx > 1.0
    waits, _, _ = waits_for(world, ScriptedWaiter(), timeout=60.0)
    waits.setpoint_answered(a)  # uav1 never answered: silent since wall 0
    waits.pace_free(Pace(0.0))
    assert a.held.vx == 4.0 and 0.0 < b.held.vx < min(4.0, b.state.vx)


def test_wait_for_detection_waits_for_the_answer_to_the_last_image_by_its_stamp():
    world = make_world(uav_ids=["uav0", "uav1"])
    v, other = world.by_id["uav0"], world.by_id["uav1"]
    # before any image, and once the last image is answered, there is nothing to wait for
    waiter = ScriptedWaiter()
    waits, log, events = waits_for(world, waiter, timeout=5.0)
    waits.wait_for_detection(v)
    assert waiter.timeouts == []
    # image at 2 s out: the answers to an older image and to the other UAV's do not end the wait
    v.last_image_ns = 2 * w.NS
    waiter.deliveries = [lambda: waits.detection_heard(v, 1 * w.NS), lambda: waits.detection_heard(other, 2 * w.NS),
                         lambda: waits.detection_heard(v, 2 * w.NS), lambda: pytest.fail("spun after the answer")]
    waits.wait_for_detection(v)
    assert len(waiter.timeouts) == 3 and 0.0 < min(waiter.timeouts) and max(waiter.timeouts) <= 5.0
    assert (v.images_detected, v.detected_image_ns, other.images_detected, v.detection_timeouts) == (2, 2 * w.NS, 1, 0)
    assert waits.detection_wait_s > 0.0 and log.lines == [] and events == []
    # an image never answered costs one timeout; the next image waits for its own answer only
    waits, log, events = waits_for(world, ScriptedWaiter(), timeout=0.02)
    v.last_image_ns = 4 * w.NS
    waits.wait_for_detection(v)
    assert v.detection_timeouts == 1 and waits.detection_wait_s >= 0.02
    assert log.texts("warning") == ["lockstep: uav0's detector did not answer the image stamped 4.000 s within "
                                    "0.02 s (timeout #1); going on"]
    assert events == [("lockstep_timeout", {"uav_id": "uav0", "party": "detector"})]
    v.last_image_ns = 6 * w.NS
    waits.waiter.deliveries = [lambda: waits.detection_heard(v, 6 * w.NS)]
    waits.wait_for_detection(v)
    assert v.detection_timeouts == 1 and v.detected_image_ns == 6 * w.NS
    assert world.counters()["uav0"]["images_detected"] == 3 and world.counters()["uav0"]["detection_timeouts"] == 1


def test_status_heard_acknowledges_and_restores_a_lost_link():
    world = make_world(uav_ids=["uav0", "uav1"])
    link = GroundLink(timeout=1.0, loss_real_time_factor=1.0)
    waits, log, events = waits_for(world, ScriptedWaiter(), link=link)
    waits.status_heard({"uav0": 2, "ghost": 9})
    assert world.by_id["uav0"].images_acked == 2 and world.by_id["uav1"].images_acked == 0
    assert log.lines == [] and events == []
    assert link.check_lost(link.status_wall + 1.0, world.now_ns) and link.lost
    waits.status_heard({"uav0": 3, "uav1": 1})
    assert not link.lost and world.by_id["uav1"].images_acked == 1
    assert log.lines[0][0] == "warning" and log.lines[0][1].startswith("ground link restored at t=0.000 s")
    assert events == [("ground_link_restored", {"captures_sent": {"uav0": 0, "uav1": 0},
                                                "acknowledged": {"uav0": 3, "uav1": 1}})]


def test_pose_goes_out_at_the_multiples_of_its_period_a_multiple_of_the_step():
    dt_ns = 100_000_000
    period = pose_period_ns(0.5, dt_ns)
    assert [k for k in range(21) if pose_due(k * dt_ns, period)] == [0, 5, 10, 15, 20]  # the 1 s epochs among them
    assert all(pose_due(k * dt_ns, pose_period_ns(0.0, dt_ns)) for k in range(3))  # 0: every step
    with pytest.raises(ValueError, match="multiple of dt"):
        pose_period_ns(0.25, dt_ns)


def test_pace_holds_simulated_time_to_its_factor_and_does_not_burst_after_a_stall():
    assert Pace(0.0).wall_target(5.0, 10 * w.NS) is None  # 0: no limit
    pace = Pace(4.0, catch_up_s=1.0)
    assert pace.wall_target(100.0, 0) == 100.0                       # counts from the first ask
    assert pace.wall_target(100.01, 2 * w.NS) == pytest.approx(100.5)  # 2 s of sim: 0.5 s of wall at 4x
    assert pace.wall_target(101.2, 4 * w.NS) == pytest.approx(101.0)   # 0.2 s behind: made up (no wait)
    # a 3 s stall (more than catch_up_s behind): the pace counts from it, no burst to catch up
    assert pace.wall_target(104.0, 5 * w.NS) == 104.0
    assert pace.wall_target(104.1, 6 * w.NS) == pytest.approx(104.25)
    # anchored where it is made (the ground link's pace counts from the loss)
    assert Pace(1.0, anchor=(50.0, 10 * w.NS)).wall_target(50.2, 11 * w.NS) == pytest.approx(51.0)


def test_a_lost_ground_link_paces_simulated_time_from_the_loss():
    link = GroundLink(timeout=3.0, loss_real_time_factor=2.0)
    assert link.pace_target(10.0, 0) is None  # not lost
    link.heard(10.0)
    assert not link.check_lost(12.0, 5 * w.NS) and link.check_lost(13.0, 5 * w.NS)
    assert link.pace_target(13.1, 6 * w.NS) == pytest.approx(13.5)  # 1 s of sim at 2x from the loss
    # a stall during the cut is made up: the cut lasts as long in flight as on the wall clock
    assert link.pace_target(17.0, 7 * w.NS) == pytest.approx(14.0)
    link.heard(14.0)
    assert link.pace_target(14.1, 7 * w.NS) is None  # restored: the lockstep's own pace again
    free = GroundLink(timeout=3.0, loss_real_time_factor=0.0)
    free.heard(0.0)
    assert free.check_lost(3.0, 0) and free.pace_target(3.1, 10 * w.NS) is None  # 0: not paced


def test_the_end_waits_for_the_ground_to_acknowledge_the_held_captures():
    world = make_world(uav_ids=["uav0", "uav1"])
    v0, v1 = world.by_id["uav0"], world.by_id["uav1"]
    v0.captures_sent, v1.captures_sent, v1.images_acked = 5, 3, 3
    link = GroundLink(timeout=1.0, loss_real_time_factor=1.0)
    waiter = ScriptedWaiter()
    waits, log, events = waits_for(world, waiter, link=link)
    link.heard(0.0)
    assert link.check_lost(1.0, world.now_ns)
    # the link comes back: a status acknowledges two of uav0's five, the next all of them
    waiter.deliveries = [lambda: None, lambda: waits.status_heard({"uav0": 2, "uav1": 3}),
                         lambda: waits.status_heard({"uav0": 5, "uav1": 3}), lambda: pytest.fail("spun after the acks")]
    assert waits.wait_for_ground_at_end(30.0) == {}
    assert len(waiter.timeouts) == 3 and max(waiter.timeouts) <= 0.25
    assert log.texts("warning")[0].startswith("mission over at t=0.000 s with captures the ground has not "
                                              "acknowledged (the ground link is lost): {'uav0': 5}")
    assert log.texts("info")[-1] == "the ground acknowledged every capture"
    assert [name for name, _ in events] == ["ground_link_restored"] and not link.lost
    # nothing held: no wait at all; a ground that never answers: bounded, logged, an event
    assert waits.wait_for_ground_at_end(30.0) == {} and len(waiter.timeouts) == 3
    v0.captures_sent = 6
    waits, log, events = waits_for(world, ScriptedWaiter(), link=link)
    assert waits.wait_for_ground_at_end(0.05) == {"uav0": 1}
    assert log.texts("error") == ["the ground did not acknowledge {'uav0': 1} capture(s) within 0.05 s "
                                  "(they are in the onboard recording)"]
    assert events == [("ground_unacknowledged_at_end", {"unacknowledged": {"uav0": 1}})]
    assert waits.wait_for_ground_at_end(0.0) == {"uav0": 1}  # 0: no wait


def test_after_the_held_captures_the_end_waits_for_the_grounds_readers_to_be_back():
    """The coverage node acknowledging is one reader back; the ground's recorder may take a
    moment longer to rediscover the simulator: its end ('finished') waits for every reader of
    /mission/events there was when the link was lost."""
    import time

    world = make_world(uav_ids=["uav0"])
    v = world.by_id["uav0"]
    v.captures_sent = 4
    readers = [3]
    link = GroundLink(timeout=1.0, loss_real_time_factor=1.0)
    waiter = ScriptedWaiter()
    waits, log, events = waits_for(world, waiter, timeout=60.0, link=link, event_readers=lambda: readers[0])
    link.heard(time.monotonic() - 5.0)
    waits.wait_for_acks([v])  # silent for 5 s: lost, with 3 readers of the events
    assert link.lost and waits.event_readers_at_loss == 3
    readers[0] = 1  # the lease dropped the ground's two

    def back(n):
        def deliver():
            readers[0] = n
        return deliver

    waiter.deliveries = [lambda: waits.status_heard({"uav0": 4}), back(2), back(3), lambda: pytest.fail("spun on")]
    assert waits.wait_for_ground_at_end(30.0) == {}
    assert readers[0] == 3 and len(waiter.deliveries) == 1 and log.texts("error") == []
    # readers that never come back: bounded by the same wait, and said
    readers[0], v.captures_sent = 1, 5
    waits.event_readers_at_loss = 3
    waiter.deliveries = [lambda: waits.status_heard({"uav0": 5})]
    assert waits.wait_for_ground_at_end(0.3) == {}
    assert log.texts("warning")[-1] == "only 1 of the 3 readers of /mission/events before the link was lost are back"
