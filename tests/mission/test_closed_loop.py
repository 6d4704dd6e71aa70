"""The closed search loop over real DDS, every node in its own process, through the harness.

terrain -> coverage/eta -> HEDAC -> controller -> simulated UAV -> coverage, recorded to MCAP
and read back with rosbags (an independent reader).
"""
from __future__ import annotations

import copy
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from ros_testlib import RosSession
from sar_mission.harness import run_mission
from sar_mission.mission_config import MissionConfig, default_mission_path, load_mission

pytestmark = pytest.mark.slow

SHORT_MISSION_S = 150.0
ETA_AFTER_SHORT_MISSION = 0.02  # stated lower bound for 150 s of one M210 at 55 m


def short_config(duration: float = SHORT_MISSION_S, controller: str = "simple", planner: str = "hedac") -> MissionConfig:
    config = load_mission(default_mission_path())
    config.end_sim_time = duration
    config.end_eta_target = 1.0
    config.controller = controller
    config.planner = planner
    return config


def summary_losses(run_dir: Path) -> dict | None:
    from sar_mission.mcap_data import recording_losses

    return recording_losses(run_dir / "mission.mcap")


def read_topic(mcap: Path, topic: str) -> list[tuple[int, object]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:  # an empty filter would mean "every connection"
            return []
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=connections)]


class LiveListener(RosSession):
    """Subscribes, in this test process, to what the graph publishes, for comparison with the MCAP."""

    def __init__(self, domain_id: int) -> None:
        from nav_msgs.msg import Odometry
        from sar_interfaces.msg import SearchStatus

        from sar_common import names
        from sar_common.ros import qos

        super().__init__(domain_id, "test_listener")
        self.status: list[tuple[int, int, float, int]] = []
        self.odometry: list[tuple[int, int, float, float, float]] = []
        self.node.create_subscription(
            SearchStatus, names.SEARCH_STATUS,
            lambda m: self.status.append((m.header.stamp.sec, m.header.stamp.nanosec, m.eta, m.images_total)),
            qos.RELIABLE)
        self.node.create_subscription(
            Odometry, names.uav_topic("uav0", names.ODOMETRY),
            lambda m: self.odometry.append((m.header.stamp.sec, m.header.stamp.nanosec, m.pose.pose.position.x,
                                            m.pose.pose.position.y, m.pose.pose.position.z)),
            qos.RELIABLE)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)  # the mission runs in the test's thread
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)
        super().close()


@pytest.fixture(scope="module")
def hedac_run(tmp_path_factory, new_ros_domain) -> tuple[Path, LiveListener, object]:
    domain_id = new_ros_domain()
    listener = LiveListener(domain_id)
    run_dir = tmp_path_factory.mktemp("closed_loop") / "run"
    try:
        result = run_mission(short_config(), run_dir, domain_id=domain_id, progress=False)
        time.sleep(0.5)
    finally:
        listener.close()
    assert result.ok, result.reason
    return run_dir, listener, result


def test_eta_never_decreases_and_ends_above_the_stated_value(hedac_run) -> None:
    run_dir, _, result = hedac_run
    statuses = read_topic(run_dir / "mission.mcap", "/search/status")
    assert len(statuses) > 10
    etas = np.array([m.eta for _, m in statuses])
    assert np.all(np.diff(etas) >= -1e-12), "eta decreased"
    assert etas[-1] > ETA_AFTER_SHORT_MISSION
    assert result.sim_time >= SHORT_MISSION_S - 1e-6


def test_uav_stays_inside_the_flight_area(hedac_run) -> None:
    run_dir, _, _ = hedac_run
    (_, area), = read_topic(run_dir / "mission.mcap", "/search/area")
    polygon = Polygon([(p.x, p.y) for p in area.flight_area.points])
    odometry = read_topic(run_dir / "mission.mcap", "/uav0/odom")
    assert len(odometry) >= SHORT_MISSION_S / 0.1 * 0.99
    outside = [(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in odometry
               if not polygon.buffer(1.0).contains(Point(m.pose.pose.position.x, m.pose.pose.position.y))]
    assert not outside, f"{len(outside)} poses outside the flight area, e.g. {outside[:3]}"


def test_mcap_holds_every_topic_and_decodes_to_the_published_values(hedac_run) -> None:
    run_dir, listener, _ = hedac_run
    from rosbags.highlevel import AnyReader

    with AnyReader([run_dir / "mission.mcap"]) as reader:
        topics = {c.topic for c in reader.connections}
    expected = {"/clock", "/terrain/elevation", "/search/area", "/search/prior", "/search/status",
                "/search/undetected", "/search/coverage", "/planner/potential", "/uav0/odom", "/uav0/pose",
                "/uav0/camera/capture", "/uav0/planner/route", "/uav0/planner/heading",
                "/uav0/setpoint/velocity", "/tf"}
    assert expected <= topics, f"missing topics: {sorted(expected - topics)}"
    # The listener in this test process is an independent observer: every message it saw
    # must be in the recording with exactly the same values, and the recording must be
    # complete (every simulator step, every acknowledged image).
    recorded_status = [(m.header.stamp.sec, m.header.stamp.nanosec, m.eta, m.images_total)
                       for _, m in read_topic(run_dir / "mission.mcap", "/search/status")]
    # (a status before the first image may precede the recorder's subscription; the harness
    # starts the simulation only once the recorder subscribes to every topic)
    mission_status = [s for s in listener.status if s[3] > 0]
    assert mission_status and set(mission_status) <= set(recorded_status)
    captures = read_topic(run_dir / "mission.mcap", "/uav0/camera/capture")
    assert max(images for *_, images in recorded_status) == len(captures)
    recorded_odometry = [(m.header.stamp.sec, m.header.stamp.nanosec, m.pose.pose.position.x,
                          m.pose.pose.position.y, m.pose.pose.position.z)
                         for _, m in read_topic(run_dir / "mission.mcap", "/uav0/odom")]
    # What the listener saw, in its order, is in the recording with the same values. How much it
    # saw depends on the machine: its discovery (in this process) may come after the start, and a
    # keep-last reader that falls behind drops the oldest; the recorder's completeness is the
    # check below (every step, and no sequence gap counted by the recorder itself).
    assert len(listener.odometry) >= 100
    index = {sample: k for k, sample in enumerate(recorded_odometry)}
    positions = [index[sample] for sample in listener.odometry]  # KeyError: a value not recorded
    assert positions == sorted(positions)
    steps = np.array([sec * 10 + round(nsec / 1e8) for sec, nsec, *_ in recorded_odometry])
    np.testing.assert_array_equal(steps, np.arange(len(steps)))  # from step 0, none missing
    # and the recorder, counting publisher sequence gaps itself, reports nothing lost
    assert summary_losses(run_dir) == {"total": 0}
    # pose and tf every pose_period (0.5 s, sim_uav.yaml) from step 0, each the odometry's state
    by_stamp = {(sec, nsec): (x, y, z) for sec, nsec, x, y, z in recorded_odometry}
    poses = [((m.header.stamp.sec, m.header.stamp.nanosec), m.pose.position)
             for _, m in read_topic(run_dir / "mission.mcap", "/uav0/pose")]
    pose_steps = [sec * 10 + round(nsec / 1e8) for (sec, nsec), _ in poses]
    assert pose_steps == list(range(0, len(steps), 5))
    for stamp, p in poses:
        assert (p.x, p.y, p.z) == by_stamp[stamp]
    tf = read_topic(run_dir / "mission.mcap", "/tf")
    assert len(tf) == len(poses)
    assert all(m.transforms[0].child_frame_id == "uav0/base_link" for _, m in tf)


def test_report_is_written(hedac_run) -> None:
    run_dir, _, result = hedac_run
    import json

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["final_eta"] == pytest.approx(result.eta, abs=1e-9)
    for name in ("trajectories.png", "eta.png", "fields.png", "motion_uav0.png"):
        assert (run_dir / name).stat().st_size > 10_000, name


def _trajectory(run_dir: Path) -> np.ndarray:
    return np.array([(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
                     for _, m in read_topic(run_dir / "mission.mcap", "/uav0/odom")])


def test_same_seed_same_trajectory(hedac_run, tmp_path, ros_domain) -> None:
    first_dir, _, _ = hedac_run
    again = run_mission(short_config(), tmp_path / "again", domain_id=ros_domain, progress=False, report=False)
    assert again.ok, again.reason
    first, second = _trajectory(first_dir), _trajectory(tmp_path / "again")
    n = min(len(first), len(second))
    assert n >= SHORT_MISSION_S / 0.1 * 0.99
    np.testing.assert_array_equal(first[:n], second[:n])


def test_two_uavs_cover_more_than_one(hedac_run, tmp_path, ros_domain) -> None:
    _, _, single = hedac_run
    config = short_config()
    config.uavs = [copy.deepcopy(config.uavs[0])]
    two = load_mission(default_mission_path().parent / "two_uav_mission.yaml")
    config.uavs = two.uavs
    result = run_mission(config, tmp_path / "two", domain_id=ros_domain, progress=False, report=False)
    assert result.ok, result.reason
    statuses = read_topic(tmp_path / "two" / "mission.mcap", "/search/status")
    last = statuses[-1][1]
    per_uav = {u.uav_id: u for u in last.uavs}
    assert set(per_uav) == {"uav0", "uav1"} and all(u.images > 0 for u in per_uav.values())
    assert last.eta > single.eta * 1.3, f"two UAVs: eta {last.eta:.4f}, one UAV: {single.eta:.4f}"


def test_lawnmower_baseline_is_selectable_and_compared(hedac_run, tmp_path, ros_domain) -> None:
    from sar_mission.report import write_report

    hedac_dir, _, _ = hedac_run
    result = run_mission(short_config(planner="lawnmower"), tmp_path / "lawnmower", domain_id=ros_domain,
                         progress=False, report=False)
    assert result.ok, result.reason
    headings = read_topic(tmp_path / "lawnmower" / "mission.mcap", "/uav0/planner/heading")
    assert headings and all(m.planner == "lawnmower" for _, m in headings)
    assert not read_topic(tmp_path / "lawnmower" / "mission.mcap", "/planner/potential")
    summary = write_report(hedac_dir / "mission.mcap", tmp_path / "compare", {"uav0": "matrice_210_v2"},
                           compare_with=[tmp_path / "lawnmower" / "mission.mcap"], labels=["hedac", "lawnmower"])
    assert (tmp_path / "compare" / "eta.png").stat().st_size > 10_000
    assert [entry["label"] for entry in summary["comparison"]] == ["hedac", "lawnmower"]
    assert all(entry["final_eta"] > 0 for entry in summary["comparison"])
