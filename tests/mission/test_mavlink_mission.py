"""A whole mission with the MAVLink bridge in the loop, against the direct simulation.

``mission.autopilot: mavlink``: per UAV a PX4-like MAVLink autopilot simulator
(``mavlink_vehicle_sim``, camera trigger at the camera's capture interval) over UDP on
loopback and a ``mavlink_bridge`` instead of sim_uav, every node on wall time with the
planner and controller free running. The same config flown by sim_uav (lockstep, simulated
time) gives the reference: eta must grow the same way at the same mission time (time since
the first odometry). Everything is read back from the recorded MCAPs with rosbags.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from sar_common.grid import GridSpec
from sar_common.presets import uav_limits
from sar_mission.harness import run_mission
from sar_mission.mission_config import MissionConfig, MissionConfigError, default_mission_path, load_mission, parse_mission

pytestmark = pytest.mark.slow

MISSION_S = 60.0             # mission time of both runs [s] (wall time for the MAVLink run)
ETA_AT_END = 0.012           # stated lower bound of eta after 60 s of one M210 at 55 m (measured: 0.023
                             # over MAVLink, 0.025 direct)
ETA_FACTOR = 1.5             # eta(MAVLink) / eta(direct sim) at the same mission time within [1/F, F]
                             # (measured 0.88-0.94 at 40-60 s: the bridge's take-off costs a few seconds)
COMPARE_AT_SINCE_CLIMB = (25.0, 35.0)  # [s] after reaching SEARCH_HEIGHT, plus the common end
HEIGHT_TOLERANCE = 1.0       # [m] below min_height_above_terrain, once reached, counts as a violation
JUMP_SLACK_M = 3.0           # [m] allowed beyond top speed x stamp interval between two odometry samples
BRIDGE_TOPICS = {"/uav0/gps/fix", "/uav0/battery", "/uav0/mavlink/status", "/uav0/camera/capture",
                 "/uav0/odom", "/uav0/pose", "/uav0/setpoint/velocity", "/tf"}


def mission_config(autopilot: str) -> MissionConfig:
    config = load_mission(default_mission_path())
    config.autopilot = autopilot
    config.controller = "simple"
    config.planner = "hedac"
    config.end_sim_time = MISSION_S
    config.end_eta_target = 1.0
    return config


def read_topic(mcap: Path, topic: str) -> list[tuple[int, object]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=connections)]


def topics(mcap: Path) -> set[str]:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        return {c.topic for c in reader.connections}


def stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


SEARCH_HEIGHT = 35.0  # [m] above the home point: the climb is over, the search has begun


def eta_series(mcap: Path, since_climb: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(mission time since the first odometry, eta) of every /search/status, in recording order.

    With ``since_climb`` the time counts from the first pose at SEARCH_HEIGHT instead, so a
    start-up delay (the bridge's link-up, arming and OFFBOARD warm-up on wall time) does not
    count against the comparison of how eta grows.
    """
    odometry = [m for _, m in read_topic(mcap, "/uav0/odom")]
    if since_climb:
        odometry = [m for m in odometry if m.pose.pose.position.z >= SEARCH_HEIGHT] or odometry
    t0 = stamp(odometry[0])
    statuses = [m for _, m in read_topic(mcap, "/search/status")]
    return np.array([stamp(m) - t0 for m in statuses]), np.array([m.eta for m in statuses])


def eta_at(times: np.ndarray, etas: np.ndarray, t: float) -> float:
    before = etas[times <= t + 1e-9]
    return float(before.max()) if before.size else 0.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory, new_ros_domain):
    base = tmp_path_factory.mktemp("mavlink_mission")
    mavlink = run_mission(mission_config("mavlink"), base / "mavlink", domain_id=new_ros_domain(), progress=False)
    assert mavlink.ok, mavlink.reason
    direct = run_mission(mission_config("sim"), base / "sim", domain_id=new_ros_domain(), progress=False, report=False)
    assert direct.ok, direct.reason
    return mavlink, direct


def test_config_autopilot_is_validated():
    data = mission_config("sim").to_dict()
    assert parse_mission(data).autopilot == "sim"
    data["mission"]["autopilot"] = "mavlink"
    assert parse_mission(data).autopilot == "mavlink"
    data["mission"]["autopilot"] = "px4"
    with pytest.raises(MissionConfigError, match="mission.autopilot must be one of"):
        parse_mission(data)
    del data["mission"]["autopilot"]
    assert parse_mission(data).autopilot == "sim"


def test_mcap_holds_the_bridge_topics_and_no_simulated_clock(runs):
    mavlink, _ = runs
    mcap = mavlink.run_dir / "mission.mcap"
    recorded = topics(mcap)
    assert BRIDGE_TOPICS <= recorded, f"missing: {sorted(BRIDGE_TOPICS - recorded)}"
    assert "/clock" not in recorded  # sim_uav did not run
    status = {kv.key: kv.value for kv in read_topic(mcap, "/uav0/mavlink/status")[-1][1].values}
    assert status["link"] == "up" and status["in_control"] == "true" and status["mode"] == "offboard"
    assert int(status["captures_published"]) >= 20 and status["images_missed"] == "0"
    # Captures come from the autopilot's trigger at the camera's 2 s interval, on wall time.
    stamps = np.array([stamp(m) for _, m in read_topic(mcap, "/uav0/camera/capture")])
    assert np.diff(stamps) == pytest.approx(2.0, abs=0.05)


def test_report_is_on_wall_time_without_false_violations(runs):
    """The report of a wall-time run: its times are wall-clock stamps (no stamp-0 sample
    making it start at 0), a real-time factor near 1, and no speed violation made up by
    odometry stamps (send time instead of sample time) or position rounding. (Accelerations
    are second differences: sub-millisecond stamp steps while the bridge's clock estimate
    converges still show there, so they are not asserted here.)"""
    mavlink, _ = runs
    summary = json.loads((mavlink.run_dir / "summary.json").read_text())
    run = summary["run"]
    assert run["sim_start_s"] > 1e9, run
    assert MISSION_S - 5.0 <= run["sim_duration_s"] <= run["wall_time_s"] + 1.0, run
    assert 0.5 <= run["real_time_factor"] <= 1.05, run
    speed = [v for v in summary["violations"] if v["quantity"] in ("horizontal_speed", "vertical_speed")]
    assert speed == [], speed


def test_eta_grows_like_the_direct_simulation(runs):
    mavlink, direct = runs
    t_mav, eta_mav = eta_series(mavlink.run_dir / "mission.mcap")
    t_sim, eta_sim = eta_series(direct.run_dir / "mission.mcap")
    assert len(eta_mav) > 20
    assert np.all(np.diff(eta_mav) >= -1e-12), "eta decreased"
    assert eta_mav[-1] > ETA_AT_END
    # the run covered the mission time (not cut short): its odometry and its statuses reach close to
    # the end (wall time: the bridge's odometry starts before the mission clock does, and the
    # statuses come with the captures, every 2 s, and the coverage node's heartbeat)
    odometry = [m for _, m in read_topic(mavlink.run_dir / "mission.mcap", "/uav0/odom")]
    assert stamp(odometry[-1]) - stamp(odometry[0]) >= MISSION_S - 5.0
    assert t_mav[-1] >= MISSION_S - 6.0
    t_mav, eta_mav = eta_series(mavlink.run_dir / "mission.mcap", since_climb=True)
    t_sim, eta_sim = eta_series(direct.run_dir / "mission.mcap", since_climb=True)
    end = min(t_mav[-1], t_sim[-1])
    for t in COMPARE_AT_SINCE_CLIMB + (end - 1.0,):
        a, b = eta_at(t_mav, eta_mav, t), eta_at(t_sim, eta_sim, t)
        assert b > 0 and 1.0 / ETA_FACTOR <= a / b <= ETA_FACTOR, (
            f"at t = {t:.0f} s eta over MAVLink {a:.5f}, direct simulation {b:.5f}")


def test_uav_stays_above_the_min_height_and_inside_the_flight_area(runs):
    mavlink, _ = runs
    mcap = mavlink.run_dir / "mission.mcap"
    (_, area), = read_topic(mcap, "/search/area")
    polygon = Polygon([(p.x, p.y) for p in area.flight_area.points]).buffer(1.0)
    (_, terrain), = read_topic(mcap, "/terrain/elevation")[-1:]
    grid = GridSpec(terrain.origin.x, terrain.origin.y, terrain.resolution, int(terrain.width), int(terrain.height))
    elevation = np.asarray(terrain.data, dtype=np.float32).reshape(grid.shape)
    samples = read_topic(mcap, "/uav0/odom")
    odometry = np.array([(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
                         for _, m in samples])
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in samples])
    assert len(odometry) > MISSION_S * 10  # about 20 Hz from the bridge
    outside = [tuple(p[:2]) for p in odometry if not polygon.contains(Point(p[0], p[1]))]
    assert not outside, f"{len(outside)} poses outside the flight area, e.g. {outside[:3]}"
    height = odometry[:, 2] - grid.sample_bilinear(elevation, odometry[:, 0], odometry[:, 1])
    h_min = area.min_height_above_terrain  # the scenario's, the one source of the limit
    reached = np.flatnonzero(height >= h_min)
    assert reached.size, f"never climbed to {h_min} m above terrain (max {height.max():.1f} m)"
    after = height[reached[0]:]
    assert after.min() >= h_min - HEIGHT_TOLERANCE, f"down to {after.min():.2f} m above terrain"
    # No jumps in the bridge's map frame: between two samples the UAV moves no farther than
    # its top speed allows in the time between their stamps (the bridge's receive times, so
    # a telemetry gap under load is allowed for; the slack covers the receive jitter). A
    # frame error (NED for ENU, a wrong origin) jumps by tens or hundreds of metres.
    v_max = uav_limits(mission_config("mavlink").uavs[0].preset).horizontal_speed_max
    step = np.hypot(*np.diff(odometry[:, :2], axis=0).T)
    allowed = 1.5 * v_max * np.diff(stamps) + JUMP_SLACK_M
    worst = int(np.argmax(step - allowed))
    assert step[worst] <= allowed[worst], (
        f"jump of {step[worst]:.1f} m in {np.diff(stamps)[worst]:.3f} s at t = {stamps[worst]:.2f} s")


def test_vehicle_home_is_on_the_terrain_and_the_sim_gets_it(tmp_path):
    from sar_common.geodesy import GeoAnchor
    from sar_mission.harness import _vehicle_home_args

    anchor = GeoAnchor(45.2368, 14.2031, 100.0)
    grid = GridSpec(-50.0, -50.0, 1.0, 100, 100)
    x = grid.origin_x + np.arange(grid.width) + 0.5
    elevation = np.tile(-0.1 * x, (grid.height, 1))  # falls 0.1 m per m eastwards
    path = tmp_path / "vehicle_terrain.npz"
    args = _vehicle_home_args(anchor, 2, (grid, elevation, anchor), path)  # 10 m east
    assert args[args.index("--terrain") + 1] == str(path)
    assert float(args[args.index("--home") + 3]) == pytest.approx(99.0, abs=0.01)
    assert "--terrain" not in _vehicle_home_args(anchor, 0)  # no terrain: flat at the anchor
