"""sim_uav as a separate process against an echo controller in the test process:
lockstep clock, captures, determinism, timeouts and the coverage acknowledgement.

Each run uses its own ROS_DOMAIN_ID (the new_ros_context fixture) and kills the process it starts.
"""
from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import pytest

from sim_uav.echo_peer import NS, EchoPeer, start_sim, stamp_ns, stop

from sar_common import names
from sar_common.ros.node_main import UNACKNOWLEDGED_WARNING
from sar_common.presets import camera_spec, uav_limits
from sar_common import frames
from sim_uav.kinematics import Setpoint, VehicleState, step

pytestmark = pytest.mark.slow

DT_NS = 100_000_000
GROUND = 100.0


def counters_from_log(text: str) -> dict:
    """The fault counters of the sim's final log line."""
    match = re.search(r"max_sim_time reached: .*counters (\{.*\})", text)
    assert match, f"no final summary in the sim log:\n{text[-2000:]}"
    return json.loads(match.group(1).replace("'", '"'))


def wall_from_log(text: str) -> float:
    """The wall seconds of the sim's stepping, from its final log line (measured by the sim from
    before its first step to after its last: the pace's guarantee, free of delivery latency)."""
    match = re.search(r"max_sim_time reached: \d+ steps in ([0-9.]+) s wall", text)
    assert match, f"no final summary in the sim log:\n{text[-2000:]}"
    return float(match.group(1))


# [wall s] what delivery latency may take off a span seen at the peer (the first clock may be
# received late, the last on time); the unpaced runs here take about 0.05 s
DELIVERY_MARGIN_S = 0.25


def run_sim(ctx, domain_id: int, params: dict, tmp_path: Path, wall_limit: float = 40.0, **peer_kwargs):
    """Start the sim, echo until it exits at max_sim_time; return (peer, log text, rc)."""
    log_path = tmp_path / f"sim_{domain_id}_{time.monotonic_ns()}.log"
    proc = start_sim(params, domain_id, log_path)
    peer = EchoPeer(params["uav_ids"], ground=GROUND, context=ctx, **peer_kwargs)
    try:
        finished = peer.spin_until(lambda: proc.poll() is not None, wall_limit)
        for _ in range(5):
            peer.waiter.spin_once(0.02)
        assert finished, f"sim did not finish within {wall_limit} s:\n{log_path.read_text()[-3000:]}"
    finally:
        stop(proc)
        peer.close()
    return peer, log_path.read_text(), proc.returncode


def nan_at_25(uav_id, k, odom):
    if k == 25:
        return (math.nan, 0.0, 0.0, 0.0)
    return (6.0 * math.cos(0.05 * k) + (1.0 if uav_id == "uav1" else 0.0), 4.0 * math.sin(0.03 * k),
            2.0 if k < 40 else -0.5, 0.3 * math.sin(0.1 * k))


def replay(sent, limits, start: VehicleState) -> list[VehicleState]:
    """The pure model flown with the setpoints the controller sent: what the sim must reproduce."""
    states = [start]
    for i, (t_ns, cmd) in enumerate(sent):
        assert t_ns == i * DT_NS
        nxt = step(states[-1], Setpoint(*cmd), limits, 0.1, 0.7, ground_z=GROUND)
        states.append(VehicleState(**{**nxt.__dict__, "t": (i + 1) * 0.1}))
    return states


def trajectory(peer, uav):
    return [
        (stamp_ns(o.header.stamp), o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z,
         o.pose.pose.orientation.z, o.pose.pose.orientation.w, o.twist.twist.linear.x, o.twist.twist.linear.y,
         o.twist.twist.linear.z, o.twist.twist.angular.z)
        for o in peer.odom[uav]
    ]


TWO_UAVS = {
    "uav_ids": ["uav0", "uav1"],
    "uav_presets": ["matrice_210_v2", "mavic_2_enterprise_dual"],
    "camera_presets": ["zenmuse_x5s", "mavic_2_enterprise_dual"],
    "capture_interval": [1.0, 0.0],  # uav1: the preset's 2 s
    "dt": 0.1,
    "seed": 7,
    "max_sim_time": 6.0,
    "wait_for_coverage_ack": False,
    "lockstep_timeout": 5.0,
}


@pytest.mark.timeout(120)
def test_lockstep_clock_captures_and_determinism(new_ros_context, tmp_path):
    runs = []
    for _ in range(2):
        peer, log, rc = run_sim(*new_ros_context(), TWO_UAVS, tmp_path, command=nan_at_25)
        assert rc == 0, log[-3000:]
        runs.append((peer, log))
    peer, log = runs[0]

    # the clock advances exactly dt per step, from 0 to max_sim_time
    assert peer.clock == [k * DT_NS for k in range(61)]
    for uav in ("uav0", "uav1"):
        assert [stamp_ns(o.header.stamp) for o in peer.odom[uav]] == peer.clock
        assert all(o.header.frame_id == names.MAP_FRAME for o in peer.odom[uav])
        assert all(o.child_frame_id == names.uav_frame(uav, names.BASE_LINK) for o in peer.odom[uav])
        # every odometry was answered once, and only those
        assert [t for t, _ in peer.sent[uav]] == peer.clock

    # start points: home and 5 m east, on the ground
    first0, first1 = peer.odom["uav0"][0].pose.pose.position, peer.odom["uav1"][0].pose.pose.position
    assert (first0.x, first0.y, first0.z) == (0.0, 0.0, GROUND)
    assert (first1.x, first1.y, first1.z) == (5.0, 0.0, GROUND)

    # captures at exact multiples of the interval, sequences 1, 2, 3, ...
    for uav, interval_ns, camera in (("uav0", NS, "zenmuse_x5s"), ("uav1", 2 * NS, "mavic_2_enterprise_dual")):
        caps = peer.captures[uav]
        count = 6 * NS // interval_ns
        assert [c.sequence for c in caps] == list(range(1, count + 1))
        assert [stamp_ns(c.header.stamp) for c in caps] == [j * interval_ns for j in range(1, count + 1)]
        spec = camera_spec(camera)
        odom_at = {stamp_ns(o.header.stamp): o for o in peer.odom[uav]}
        for c in caps:
            assert c.uav_id == uav and c.camera_model == camera and c.header.frame_id == names.MAP_FRAME
            assert (c.horizontal_fov, c.vertical_fov) == (spec.horizontal_fov, spec.vertical_fov)
            assert (c.image_width, c.image_height) == (spec.image_width, spec.image_height)
            o = odom_at[stamp_ns(c.header.stamp)]
            p = o.pose.pose.position
            assert (c.camera_pose.position.x, c.camera_pose.position.y, c.camera_pose.position.z) == (p.x, p.y, p.z)
            q = c.camera_pose.orientation
            quat = (q.x, q.y, q.z, q.w)
            yaw = 2.0 * math.atan2(o.pose.pose.orientation.z, o.pose.pose.orientation.w)
            view = frames.rotate(quat, (0.0, 0.0, 1.0))
            assert view == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)      # nadir
            width_axis = frames.rotate(quat, (1.0, 0.0, 0.0))
            assert width_axis == pytest.approx((math.sin(yaw), -math.cos(yaw), 0.0), abs=1e-12)  # body right

    # the sim flies exactly the pure model with the setpoints sent (NaN at step 25 -> hover)
    for uav, preset, start in (("uav0", "matrice_210_v2", (0.0, 0.0)), ("uav1", "mavic_2_enterprise_dual", (5.0, 0.0))):
        limits = uav_limits(preset)
        expected = replay(peer.sent[uav][:-1], limits, VehicleState(x=start[0], y=start[1], z=GROUND))
        got = peer.odom[uav]
        assert len(expected) == len(got)
        for e, o in zip(expected, got):
            p = o.pose.pose.position
            assert (p.x, p.y, p.z) == (e.x, e.y, e.z)
            bvx, bvy = frames.map_to_body_velocity(e.vx, e.vy, e.yaw)
            assert o.twist.twist.linear.x == pytest.approx(bvx, abs=1e-12)
            assert o.twist.twist.linear.y == pytest.approx(bvy, abs=1e-12)
            assert o.twist.twist.angular.z == e.yaw_rate
            assert math.hypot(o.twist.twist.linear.x, o.twist.twist.linear.y) <= limits.horizontal_speed_max + 1e-9
        assert got[-1].pose.pose.position.z > GROUND + 1.0  # it did climb

    counters = counters_from_log(log)
    for uav in ("uav0", "uav1"):
        assert counters[uav]["rejected_setpoints"] == 1
        assert counters[uav]["setpoint_timeouts"] == 0
    assert re.search(r"non-finite setpoint", log)

    # same seed, same setpoints: bit-identical trajectories and captures
    other = runs[1][0]
    for uav in ("uav0", "uav1"):
        assert trajectory(other, uav) == trajectory(peer, uav)
        assert [(c.camera_pose.position.x, c.camera_pose.position.y, c.camera_pose.orientation.z)
                for c in other.captures[uav]] == [
                   (c.camera_pose.position.x, c.camera_pose.position.y, c.camera_pose.orientation.z)
                   for c in peer.captures[uav]]


@pytest.mark.timeout(90)
def test_timeout_logs_counts_and_brakes(new_ros_context, tmp_path):
    params = {
        "uav_ids": ["uav0"],
        "start_height": 30.0,
        "max_sim_time": 5.0,
        "wait_for_coverage_ack": False,
        "lockstep_timeout": 0.15,
        "setpoint_decay_time": 0.5,
    }
    stop_at = 2.0  # the controller answers up to t = 2.0 s, then falls silent
    peer, log, rc = run_sim(*new_ros_context(), params, tmp_path, answer_until=stop_at,
                            command=lambda u, k, o: (8.0, 0.0, 0.0, 0.0))
    assert rc == 0, log[-3000:]
    assert peer.clock == [k * DT_NS for k in range(51)]  # it never froze
    silent_steps = 50 - 20
    counters = counters_from_log(log)
    assert counters["uav0"]["setpoint_timeouts"] == silent_steps
    assert "lockstep: no /uav0/setpoint/velocity stamped 2.100 s within 0.15 s (timeout #1)" in log
    speeds = [math.hypot(o.twist.twist.linear.x, o.twist.twist.linear.y) for o in peer.odom["uav0"]]
    assert speeds[20] > 3.0                      # it was flying when the controller stopped
    after = speeds[21:]
    assert all(b <= a + 1e-12 for a, b in zip(after, after[1:]))  # braking, never speeding up
    assert after[-1] < 0.5                        # and close to hover
    zs = [o.pose.pose.position.z for o in peer.odom["uav0"]]
    assert max(zs) - min(zs) < 1e-9               # height held


@pytest.mark.timeout(90)
def test_bytes_that_are_no_setpoint_are_reported_and_the_real_one_is_flown(new_ros_context, tmp_path):
    params = {"uav_ids": ["uav0"], "start_height": 30.0, "max_sim_time": 1.0, "wait_for_coverage_ack": False,
              "lockstep_timeout": 5.0}
    peer, log, rc = run_sim(*new_ros_context(), params, tmp_path, garbage_at=frozenset({3}))
    assert rc == 0, log[-3000:]
    assert peer.clock == [k * DT_NS for k in range(11)]
    assert re.search(r"uav0: ignoring setpoint: \d+ bytes are no geometry_msgs/msg/TwistStamped", log), log
    assert counters_from_log(log)["uav0"]["setpoint_timeouts"] == 0  # the setpoint after the bytes was taken


@pytest.mark.timeout(90)
def test_coverage_ack_blocks_the_clock(new_ros_context, tmp_path):
    ctx, domain = new_ros_context()
    params = {
        "uav_ids": ["uav0"],
        "capture_interval": [0.5],
        "max_sim_time": 1.5,
        "wait_for_coverage_ack": True,
        "lockstep_timeout": 20.0,
    }
    log_path = tmp_path / "sim_ack.log"
    proc = start_sim(params, domain, log_path)
    peer = EchoPeer(["uav0"], ground=GROUND, context=ctx, ack=False)
    try:
        assert peer.spin_until(lambda: len(peer.captures["uav0"]) == 1, 30.0), log_path.read_text()[-3000:]
        assert stamp_ns(peer.captures["uav0"][0].header.stamp) == 5 * DT_NS
        # unacknowledged: the clock stays before the capture's step
        peer.spin_until(lambda: False, 0.8)
        assert peer.clock[-1] == 4 * DT_NS
        # an acknowledgement for another UAV or for fewer images does not release it
        peer.acked["uav9"] = 5
        peer.uav_ids.append("uav9")
        peer.send_ack("uav0", 0)
        peer.spin_until(lambda: False, 0.5)
        assert peer.clock[-1] == 4 * DT_NS
        # the right one does; from then on every capture is acknowledged
        peer.ack = True
        peer.send_ack("uav0", 1)
        assert peer.spin_until(lambda: proc.poll() is not None, 30.0), log_path.read_text()[-3000:]
        for _ in range(5):
            peer.waiter.spin_once(0.02)
    finally:
        stop(proc)
        peer.close()
    log = log_path.read_text()
    assert proc.returncode == 0, log[-3000:]
    assert peer.clock == [k * DT_NS for k in range(16)]
    assert [c.sequence for c in peer.captures["uav0"]] == [1, 2, 3]
    counters = counters_from_log(log)
    assert counters["uav0"]["ack_timeouts"] == 0 and counters["uav0"]["images_acked"] == 3


@pytest.mark.timeout(60)
def test_lockstep_is_held_to_its_real_time_factor_and_stays_exact(new_ros_context, tmp_path):
    """real_time_factor in lockstep is a ceiling: 2 s of simulated time in no less than 0.5 s of
    wall time at 4x (unpaced, about 0.05 s here), every step still answered in order."""
    params = {**TWO_UAVS, "max_sim_time": 2.0, "real_time_factor": 4.0}
    peer, log, rc = run_sim(*new_ros_context(), params, tmp_path)
    assert rc == 0, log[-3000:]
    assert peer.clock == [k * DT_NS for k in range(21)]
    for uav in ("uav0", "uav1"):
        assert [t for t, _ in peer.sent[uav]] == peer.clock
    # the sim paces the step from 2.0 s (its last setpoint wait) to 2.0 / 4 s after its first
    assert wall_from_log(log) >= 2.0 / 4.0, log[-2000:]
    # seen from outside: the state at 2.0 s went out after the pace of the step from 1.9 s
    assert peer.clock_wall[-1] - peer.clock_wall[0] >= 1.9 / 4.0 - DELIVERY_MARGIN_S


@pytest.mark.timeout(60)
def test_free_running_paced_and_hovering_without_setpoints(new_ros_context, tmp_path):
    params = {
        "uav_ids": ["uav0", "uav1"],
        "start_offsets": [10.0, -20.0],  # uav1 gets the default spacing: (5, 0)
        "start_height": 50.0,
        "lockstep": False,
        "real_time_factor": 4.0,
        "max_sim_time": 2.0,
        "wait_for_coverage_ack": False,
    }
    peer, log, rc = run_sim(*new_ros_context(), params, tmp_path, answer_until=-1.0)
    assert rc == 0, log[-3000:]
    assert peer.clock == [k * DT_NS for k in range(21)]
    # real_time_factor 4: 2 s of sim in no less than 0.5 s (unpaced: ~0.02 s); a ceiling, so
    # a slow machine may take longer
    assert wall_from_log(log) >= 2.0 / 4.0, log[-2000:]
    assert peer.clock_wall[-1] - peer.clock_wall[0] >= 1.9 / 4.0 - DELIVERY_MARGIN_S
    for uav, start in (("uav0", (10.0, -20.0)), ("uav1", (5.0, 0.0))):
        positions = {(o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z) for o in peer.odom[uav]}
        assert positions == {(start[0], start[1], GROUND + 50.0)}  # hover: nothing commanded
        assert not peer.sent[uav]


@pytest.mark.timeout(30)
def test_bad_parameters_stop_with_a_clear_message(tmp_path, ros_domain):
    for params, message in (
        ({"uav_presets": ["no_such_uav"]}, "unknown UAV preset 'no_such_uav'"),
        ({"uav_ids": ["uav0", "uav1"], "camera_presets": ["zenmuse_x5s"] * 3}, "parameter 'camera_presets'"),
        ({"dt": -0.1}, "parameter 'dt'"),
    ):
        log_path = tmp_path / "bad.log"
        proc = start_sim(params, ros_domain, log_path)
        try:
            proc.wait(timeout=20)
        finally:
            stop(proc)
        text = log_path.read_text()
        assert proc.returncode == 2, text
        assert message in text, text


def test_terrain_block_max_bounds_every_cell_around_it():
    """The ground-contact shortcut may only skip sampling where no terrain is near."""
    import numpy as np

    from sim_uav.world import TERRAIN_BLOCK, terrain_block_max

    values = np.random.default_rng(3).normal(0.0, 30.0, (45, 29)).astype(np.float32)
    values[5, 7] = np.nan
    bound = terrain_block_max(values)
    for r in range(values.shape[0]):
        for c in range(values.shape[1]):
            if not np.isfinite(values[r, c]):
                continue
            # the cell's own block and each neighbouring block must bound it
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    br, bc = r // TERRAIN_BLOCK + dr, c // TERRAIN_BLOCK + dc
                    if 0 <= br < len(bound) and 0 <= bc < len(bound[0]):
                        assert values[r, c] <= bound[br][bc]




@pytest.mark.timeout(120)
def test_a_signal_stops_the_sim_after_its_readers_acknowledged_what_it_sent(new_ros_context, tmp_path):
    """SIGINT stops the loop with the context still valid, so the sim waits (bounded) until its
    readers acknowledged its last samples. A reader that cannot answer (stopped with SIGSTOP)
    leaves them unacknowledged: the sim says which topics, and still exits 0."""
    import signal

    from ros_testlib import start_recorder
    from wait_testlib import scaled

    ctx, domain_id = new_ros_context()
    params = {"uav_ids": ["uav0"], "lockstep": False, "real_time_factor": 1.0, "max_sim_time": 0.0,
              "wait_for_coverage_ack": False, "wait_for_recorder": "mcap_recorder"}
    peer = EchoPeer(params["uav_ids"], ground=GROUND, context=ctx, answer_until=-1.0)
    reader = start_recorder(tmp_path / "reader.mcap", domain_id, tmp_path / "reader.log")  # a real reliable reader
    try:
        for run, stop_reader in (("live", False), ("stopped", True)):
            log_path = tmp_path / f"sim_{run}.log"
            proc = start_sim(params, domain_id, log_path)
            try:
                start = len(peer.clock)
                assert peer.spin_until(lambda: len(peer.clock) >= start + 5 or proc.poll() is not None,
                                       scaled(60.0)), log_path.read_text()[-3000:]
                assert proc.poll() is None, log_path.read_text()[-3000:]
                if stop_reader:
                    reader.send_signal(signal.SIGSTOP)
                    seen = len(peer.clock)
                    assert peer.spin_until(lambda: len(peer.clock) >= seen + 3, scaled(30.0))  # sent, unanswered
                proc.send_signal(signal.SIGINT)
                assert peer.spin_until(lambda: proc.poll() is not None, scaled(30.0)), log_path.read_text()[-3000:]
            finally:
                if stop_reader:
                    reader.send_signal(signal.SIGCONT)
                stop(proc)
            log = log_path.read_text()
            assert proc.returncode == 0, log[-3000:]
            if stop_reader:
                assert UNACKNOWLEDGED_WARNING in log and names.uav_topic("uav0", names.ODOMETRY) in log, log[-3000:]
            else:
                assert UNACKNOWLEDGED_WARNING not in log, log[-3000:]
    finally:
        reader.send_signal(signal.SIGCONT)
        stop(reader)
        peer.close()
