"""The live view on a flying mission, with Foxglove's own client; then replay and what-if of its recording.

One mission (the default scenario, shortened) runs through the harness with the live view
on. While it flies, two Foxglove WebSocket clients built only from Foxglove's npm packages
(@foxglove/ws-protocol, @foxglove/rosmsg, @foxglove/rosmsg2-serialization) connect: one
decodes odometry, the grids, markers and fixes with Foxglove's ROS 2 CDR reader and is
compared with the MCAP read back by rosbags; the other subscribes to everything and reads
nothing for 10 s. The recording is then replayed to a subscriber in another process, and a
what-if with the run's own recall table must give the recorded eta exactly.
"""
from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from js_client import report, start_client
from wait_testlib import scaled
from sar_common import names
from sar_mission.harness import run_mission
from sar_mission.mission_config import default_mission_path, load_mission

pytestmark = pytest.mark.slow

MISSION_S = 240.0  # long enough that the stalled client stalls while the mission flies
STALL_S = 10.0
REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float, alive) -> bool:
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline and alive():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.2)
    return False


def read_topic(mcap: Path, topic: str) -> list[tuple[int, object]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            return []
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=connections)]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, new_ros_domain):
    run_dir = tmp_path_factory.mktemp("live") / "run"
    config = load_mission(default_mission_path())
    config.end_sim_time = MISSION_S
    config.live_view = True
    config.live_view_port = free_port()
    url = f"ws://127.0.0.1:{config.live_view_port}"
    holder: dict = {}
    domain = new_ros_domain()
    thread = threading.Thread(
        target=lambda: holder.update(result=run_mission(config, run_dir, domain_id=domain, progress=False)),
        daemon=True)
    thread.start()
    clients = {}
    if wait_for_port(config.live_view_port, 180.0, thread.is_alive):
        topics = ",".join([names.uav_topic("uav0", names.ODOMETRY) + ":3", names.UNDETECTED_GRID + ":2",
                           names.AREA_MARKERS + ":1", names.uav_topic("uav0", names.GNSS_FIX) + ":2",
                           names.TERRAIN_GRID + ":1", names.ROUTE_MARKERS + ":1"])
        clients["decode"] = start_client(url, "--topics", topics, "--timeout", "150")
        clients["slow"] = start_client(url, "--all", "--stall", str(STALL_S), "--stall-after", names.CLOCK,
                                       "--timeout", "200")
    reports = {name: report(p, timeout=200) for name, p in clients.items()}
    thread.join(timeout=600)
    assert "result" in holder, "the mission did not end"
    return holder["result"], reports, run_dir


def test_mission_flies_with_the_live_view(live_run):
    result, reports, run_dir = live_run
    assert result.ok, result.reason
    assert set(reports) == {"decode", "slow"}, "the live view's port never opened"
    assert result.sim_time >= MISSION_S - 1e-6
    # the slow viewer did not hold the lockstep: no simulator timeout, every step taken
    events = [json.loads(m.data) for _, m in read_topic(run_dir / "mission.mcap", names.MISSION_EVENTS)]
    assert not [e for e in events if e.get("event") == "lockstep_timeout"]
    finished = [e for e in events if e.get("event") == "finished"]
    if finished:
        counters = finished[-1]["counters"]["uav0"]
        assert counters["setpoint_timeouts"] == 0 and counters["ack_timeouts"] == 0


def test_foxglove_client_decodes_odometry_grid_markers_fix(live_run):
    _, reports, run_dir = live_run
    rep = reports["decode"]
    assert not [e for e in rep["errors"] if e not in ("closed",)], rep["errors"]
    mcap = run_dir / "mission.mcap"
    # every channel is ros2msg + cdr, and the graph's topics are offered
    for topic, channel in rep["advertised"].items():
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", topic
    for topic in (names.CLOCK, names.SEARCH_AREA, names.UNDETECTED_DENSITY, names.TERRAIN_ELEVATION,
                  names.uav_topic("uav0", names.ODOMETRY), names.UNDETECTED_GRID, names.AREA_MARKERS):
        assert topic in rep["advertised"], topic
    topics = rep["topics"]

    odom = topics[names.uav_topic("uav0", names.ODOMETRY)]
    assert odom["schemaName"] == "nav_msgs/msg/Odometry" and odom["count"] >= 3
    first = odom["first"]
    assert first["header"]["frame_id"] == names.MAP_FRAME
    assert first["child_frame_id"] == names.uav_frame("uav0", names.BASE_LINK)
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec): m
                for _, m in read_topic(mcap, names.uav_topic("uav0", names.ODOMETRY))}
    stamp = (first["header"]["stamp"]["sec"], first["header"]["stamp"]["nsec"])
    assert stamp in recorded, "the decoded odometry is not in the recording"
    position = recorded[stamp].pose.pose.position
    assert first["pose"]["pose"]["position"] == {"x": position.x, "y": position.y, "z": position.z}

    grid = topics[names.UNDETECTED_GRID]
    assert grid["schemaName"] == "nav_msgs/msg/OccupancyGrid"
    info, data = grid["last"]["info"], grid["last"]["data"]
    m = read_topic(mcap, names.UNDETECTED_DENSITY)[-1][1]
    assert (info["width"], info["height"]) == (m.width, m.height)
    assert info["resolution"] == pytest.approx(m.resolution)
    assert (info["origin"]["position"]["x"], info["origin"]["position"]["y"]) == (m.origin.x, m.origin.y)
    assert data["length"] == m.width * m.height
    values = np.asarray(m.data, dtype=np.float32)
    assert data["head"] == [-1 if not math.isfinite(v) else data["head"][i] for i, v in enumerate(values[:8])]
    assert 0 < data["sum"] <= 100 * np.isfinite(values).sum()

    area = read_topic(mcap, names.SEARCH_AREA)[-1][1]
    markers = topics[names.AREA_MARKERS]["first"]["markers"]
    assert markers["length"] == 1 + len(area.no_fly_zones) + 2 * len(area.zones)
    flight = markers["head"][0]
    assert flight["ns"] == "flight_area" and flight["type"] == 4  # LINE_STRIP
    assert flight["points"]["length"] == len(area.flight_area.points) + 1  # closed ring

    fix = topics[names.uav_topic("uav0", names.GNSS_FIX)]["first"]
    assert fix["status"]["status"] == 0  # STATUS_FIX
    assert abs(fix["latitude"] - area.anchor.latitude) < 0.05 and abs(fix["longitude"] - area.anchor.longitude) < 0.05
    terrain = topics[names.TERRAIN_GRID]["first"]
    assert terrain["info"]["width"] > 0 and terrain["data"]["length"] == terrain["info"]["width"] * terrain["info"]["height"]
    routes = topics[names.ROUTE_MARKERS]["first"]["markers"]
    assert routes["length"] >= 1 and routes["head"][0]["points"]["length"] >= 2


def test_slow_client_loses_messages_and_they_are_counted(live_run):
    _, reports, run_dir = live_run
    rep = reports["slow"]
    assert rep["stalled_s"] >= STALL_S
    received = sum(t["count"] for t in rep["topics"].values())
    assert received > 0, rep["errors"]
    status = [m for _, m in read_topic(run_dir / "mission.mcap", names.LIVE_VIEW_STATUS)]
    assert status, "no /live_view/status in the recording"
    last = {kv.key: kv.value for kv in status[-1].values}
    # the slow client is the one that subscribed to every topic
    clients = {k.split(".")[0] for k in last if k.startswith("client")}
    slow = max(clients, key=lambda c: int(last[f"{c}.subscriptions"]))
    offered = int(last[f"{slow}.offered"])
    counted = int(last[f"{slow}.dropped"]) + int(last["sdk_outbox_full_warnings"])
    # what the server offered it but it never got was lost on the way, and the server says it dropped
    assert offered > received
    assert counted >= 1, last


def test_replay_republishes_every_message_in_order(live_run, tmp_path, ros_domain):
    _, _, run_dir = live_run
    mcap = run_dir / "mission.mcap"
    from sar_live_view.replay import recorded_messages, recorded_topics

    topics = recorded_topics(mcap)
    chosen = [names.CLOCK, names.uav_topic("uav0", names.ODOMETRY), names.SEARCH_STATUS, names.UNDETECTED_DENSITY,
              names.SEARCH_AREA]
    out = tmp_path / "received.jsonl"
    env = {**__import__("os").environ, "ROS_DOMAIN_ID": str(ros_domain)}
    listener = subprocess.Popen([sys.executable, str(Path(__file__).parent / "raw_listener.py"), str(mcap), str(out),
                                 *chosen], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # the listener subscribes to READY_TOPIC once its own readers matched the replay's writers
        # latched topics keep their recorded depth 1: waiting for the acks is what makes 20x lossless
        replay = subprocess.run(["replay", str(mcap), "--rate", "20", "--wait-for-acks", "5000",
                                 "--wait-for-subscription", *chosen, "/replay_test/listener_ready"],
                                env=env, capture_output=True, text=True, timeout=300)
        assert replay.returncode == 0, replay.stdout + replay.stderr
    finally:
        listener_out, _ = listener.communicate(timeout=120)
    assert listener.returncode == 0, listener_out
    assert " 0 not acknowledged" in replay.stdout, replay.stdout
    got: dict[str, list[str]] = {t: [] for t in chosen}
    for line in out.read_text().splitlines():
        item = json.loads(line)
        got[item["topic"]].append(item["sha"])
    import hashlib

    expected: dict[str, list[str]] = {t: [] for t in chosen}
    for message in recorded_messages(mcap, set(chosen)):
        expected[message.topic].append(hashlib.sha256(message.data).hexdigest())
    for topic in chosen:
        assert len(expected[topic]) == topics[topic].count > 0, topic
        assert got[topic] == expected[topic], f"{topic}: {len(got[topic])} of {len(expected[topic])} or out of order"


def test_what_if_with_the_recorded_table_reproduces_eta_exactly(live_run, tmp_path):
    _, _, run_dir = live_run
    from sar_mission.report import main as report_main
    from sar_mission.whatif import recompute_eta, coverage_parameters, load_search, recorded_eta_per_capture
    from coverage_tracker.recall import RecallTable, measured_table_path

    search = load_search(run_dir / "mission.mcap")
    params = coverage_parameters(run_dir)
    _, eta = recompute_eta(search, RecallTable.load(params["recall_table"] or None), params)
    recorded = recorded_eta_per_capture(search)
    assert np.isfinite(recorded).sum() == len(search.captures) > 10
    assert np.array_equal(eta, recorded), np.max(np.abs(eta - recorded))
    # another table (the run used Table 1; the shipped detector's measured one): another curve, through the CLI
    other = measured_table_path()
    assert Path(RecallTable.load(params["recall_table"] or None).source).resolve() != other.resolve()
    assert report_main([str(run_dir), "--recall", str(other), "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "whatif.json").read_text())
    assert (tmp_path / "eta_whatif.png").stat().st_size > 10000
    assert result["max_abs_diff_recorded_table"] == 0.0
    assert result["final_eta_whatif"] < result["final_eta_recorded"]  # the measured model sees less than Table 1


def test_the_layout_reads_topics_the_run_records(live_run):
    _, _, run_dir = live_run
    layout = json.loads((REPO / "docs" / "foxglove" / "search_layout.json").read_text())
    from sar_live_view.replay import recorded_topics

    recorded = set(recorded_topics(run_dir / "mission.mcap"))
    panels = layout["configById"]
    used = set(panels["3D!search"]["topics"]) | {panels["map!search"]["followTopic"]}
    used |= {p["value"].split(".")[0] for p in panels["Plot!eta"]["paths"]}
    used |= {c["topicPath"] for k, c in panels.items() if k.startswith("RawMessages!")}
    single_uav = {t for t in used if not t.startswith("/uav1/")}  # the default mission flies uav0 only
    assert single_uav <= recorded, single_uav - recorded
    # every panel the mosaic names is configured
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert set(leaves(layout["layout"])) == set(panels)


def test_replay_live_serves_the_recording_to_foxglove(live_run, ros_domain):
    _, _, run_dir = live_run
    import os

    port = free_port()
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    replay = subprocess.Popen(["replay", str(run_dir), "--rate", "2", "--live", "--live-port", str(port),
                               "--linger", "0"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for_port(port, 120.0, lambda: replay.poll() is None), "the replay's live view never listened"
        odom = names.uav_topic("uav0", names.ODOMETRY)
        rep = report(start_client(f"ws://127.0.0.1:{port}", "--topics", f"{names.CLOCK}:3,{odom}:3,"
                                  f"{names.UNDETECTED_GRID}:1", "--timeout", "120"), timeout=180)
    finally:
        replay.terminate()
        out, _ = replay.communicate(timeout=60)
    assert not [e for e in rep["errors"] if e != "closed"], (rep["errors"], out)
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in read_topic(run_dir / "mission.mcap", odom)}
    header = rep["topics"][odom]["last"]["header"]["stamp"]
    assert (header["sec"], header["nsec"]) in recorded
    assert rep["topics"][names.CLOCK]["count"] >= 3
