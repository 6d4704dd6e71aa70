"""What the radio link carries in a mission: bytes per second per topic, both ways.

    sudo python bench/bench_link.py [--duration 300] [--config MISSION.yaml]

Flies the mission split over two network namespaces (ground, onboard uav0) joined by a
veth pair, the same set-up as tests/twohost (needs root), and prints a markdown table:

- per topic that crosses the link, its direction, messages and payload bytes (the CDR the
  ground's recording holds) per second of flight (simulated second = real flight second),
  and the nodes on the other side that read it: DDS over unicast sends every remote reader
  its own copy, so the link carries payload x readers (plus RTPS headers, heartbeats and
  acknowledgements);
- the bytes that actually went through the veth each way, per second of flight and per
  wall second of the run, and the share the topics' payload x readers explain.

Ground-only topics (the potential, coverage and m rasters) never cross: no onboard node
reads them. Images never cross either (with the detector, it runs on board and only
detections go; without it no image is published).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "twohost"))

from netns_testlib import make_network  # noqa: E402
from twohost_testlib import RoleRun, role_args, run_roles, wait_until  # noqa: E402

from sar_mission.mission_config import GROUND_PROCESSES  # noqa: E402

DOMAIN = 75
# The ground role's node names: its processes (the mission's one list; the planner process is
# one of the two planner nodes) and its harness's monitor. (The aircraft's harness has a
# monitor of the same name, reading its UAV's pose on board: counted as a ground reader
# here, since the graph shows names, not hosts.)
GROUND_NODES = ({p for p in GROUND_PROCESSES if p != "planner"}
                | {"hedac_planner", "lawnmower_planner", "mission_monitor"})
GRAPH_SCRIPT = r"""
import json, sys, time, rclpy
rclpy.init()
node = rclpy.create_node("link_graph_probe")
time.sleep(6.0)
out = {}
for topic, _ in node.get_topic_names_and_types():
    out[topic] = {"pub": sorted({i.node_name for i in node.get_publishers_info_by_topic(topic)} - {"link_graph_probe"}),
                  "sub": sorted(i.node_name for i in node.get_subscriptions_info_by_topic(topic)
                                if i.node_name != "link_graph_probe")}
print(json.dumps(out))
"""


def topic_payloads(mcap_path: Path) -> tuple[dict[str, list[int]], float]:
    """{topic: [messages, payload bytes]} of the recording and its simulated duration [s]."""
    from mcap.reader import make_reader

    sizes: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    first = last = None
    with open(mcap_path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            entry = sizes[channel.topic]
            entry[0] += 1
            entry[1] += len(message.data)
            if channel.topic == "/clock":
                first = message.log_time if first is None else first
                last = message.log_time
    return dict(sizes), (last - first) / 1e9 if first is not None else 0.0


def probe_graph(host, env_profile: Path) -> dict[str, dict[str, list[str]]]:
    """Publishers and subscribers of every topic, seen from ``host`` while the mission runs."""
    import os

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), FASTRTPS_DEFAULT_PROFILES_FILE=str(env_profile))
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
        handle.write(GRAPH_SCRIPT)
    out = subprocess.run(host.exec_prefix() + [sys.executable, handle.name], capture_output=True, text=True,
                         env=env, timeout=120).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds to fly")
    parser.add_argument("--config", type=Path, default=REPO / "src" / "sar_mission" / "config" / "default_mission.yaml")
    parser.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_link_"))
    net = make_network("bl13", ["g", "a"], 14)
    ground, aircraft = net.hosts
    graph: dict = {}
    try:
        runs = [RoleRun(ground, role_args(args.config, args.duration, DOMAIN, "ground", [aircraft.address]),
                        out / "ground", out / "ground.log"),
                RoleRun(aircraft, role_args(args.config, args.duration, DOMAIN, "onboard", [ground.address], ["uav0"]),
                        out / "onboard", out / "onboard.log")]
        counters: dict[str, tuple[int, int]] = {}

        def during(runs: list[RoleRun]) -> None:
            wait_until(lambda: runs[0].sim_time > 0.0, 600, "the mission to start")
            counters["start"] = aircraft.link_bytes()
            counters["start_wall"] = time.monotonic()
            graph.update(probe_graph(ground, out / "ground" / "fastdds_link.xml"))
            wait_until(lambda: all(r.popen.poll() is not None for r in runs) or runs[0].sim_time >= args.duration,
                       3600, "the end")
            counters["end"] = aircraft.link_bytes()
            counters["end_wall"] = time.monotonic()

        run_roles(runs, timeout=3600, during=during)
    finally:
        net.close()
    sizes, sim_s = topic_payloads(out / "ground" / "mission.mcap")
    rx = counters["end"][0] - counters["start"][0]  # at the aircraft: ground -> aircraft
    tx = counters["end"][1] - counters["start"][1]
    wall = counters["end_wall"] - counters["start_wall"]
    print(f"# {args.config.name}: {sim_s:.0f} s of flight in {wall:.0f} s wall, real-time factor {sim_s / wall:.1f} "
          f"(ground MCAP {out / 'ground'})\n")
    print("| topic | direction | msgs/s | payload B/msg | payload B/s | readers across | link B/s (payload x readers) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    explained = {"up": 0.0, "down": 0.0}
    for topic in sorted(sizes):
        pubs = set(graph.get(topic, {}).get("pub", []))
        subs = graph.get(topic, {}).get("sub", [])
        onboard_pub = bool(pubs - GROUND_NODES)
        ground_pub = bool(pubs & GROUND_NODES)
        if onboard_pub and not ground_pub:
            direction, readers = "aircraft -> ground", [s for s in subs if s in GROUND_NODES]
            key = "up"
        elif ground_pub and not onboard_pub:
            direction, readers = "ground -> aircraft", [s for s in subs if s not in GROUND_NODES]
            key = "down"
        else:
            continue  # both sides publish (/mission/events, /rosout): small, left out
        if not readers:
            continue
        count, payload = sizes[topic]
        rate = payload / sim_s
        who = f"{len(readers)} ({', '.join(readers)})"
        if count <= 2:  # latched state sent once at the start (before the measured window)
            print(f"| `{topic}` | {direction} | once | {payload / count:.0f} | - | {who} | "
                  f"once: {payload * len(readers)} B |")
            continue
        explained[key] += rate * len(readers)
        print(f"| `{topic}` | {direction} | {count / sim_s:.2f} | {payload / count:.0f} | {rate:.0f} | "
              f"{who} | {rate * len(readers):.0f} |")
    print()
    print(f"veth, aircraft -> ground: {tx / sim_s:.0f} B per flight second ({tx / wall:.0f} B per wall second), "
          f"topics' payload x readers {explained['up']:.0f} B/s ({explained['up'] / max(tx / sim_s, 1e-9):.0%})")
    print(f"veth, ground -> aircraft: {rx / sim_s:.0f} B per flight second ({rx / wall:.0f} B per wall second), "
          f"topics' payload x readers {explained['down']:.0f} B/s ({explained['down'] / max(rx / sim_s, 1e-9):.0%})")
    print("The rest of the veth bytes: RTPS headers, heartbeats (every 0.1 wall s per writer and remote reader), "
          "acknowledgements and discovery; the wall-clock part of it is per wall second, so at a real-time "
          "factor of 1 it weighs more per flight second than at the factor measured here.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
