"""``replay RUN/mission.mcap [--rate 10] [--live]``: a recorded run published back onto its topics.

What ``ros2 bag play`` does, for the venv without ros2cli: every message's CDR bytes go out
unchanged on its topic, in log-time order, paced at ``--rate`` times the recorded time,
with the recording's own ``/clock`` (or, for a recording without one, a ``/clock`` made
from the log times), so nodes under ``use_sim_time`` run against it. Each topic gets the
QoS its recorded publishers offered (latched topics stay latched). ``--live`` serves the
replay to Foxglove (the live view node, in this process), with the visualisation node
too when the recording lacks its topics. ``--wait-for-acks MS`` makes the replay lossless
for reliable readers: a latched topic keeps its recorded depth (often 1), so at a high rate
a slow reader could otherwise miss a sample its writer had already replaced. The replay
waits only when a writer's history is full (every message of a depth-1 topic, every
thousandth of a volatile one): a wait per message would follow the DDS heartbeat period,
which is why the replay runs with the project's Fast DDS profile (0.1 s heartbeats,
``sar_common.dds_profile``) unless the environment names another.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from mission_recorder.schemas import import_message_type
from sar_common import names
from sar_common.dds_profile import with_default_profile
from sar_live_view.replay import Pacer, RecordedTopic, ReplayError, recorded_messages, recorded_topics

NODE_NAME = "replay"
WAIT_TIMEOUT_S = 120.0
MATCH_SETTLE_S = 1.0  # after a subscriber is seen, for its side of the match to complete too


def publisher_profile(topic: RecordedTopic, depth: int) -> QoSProfile:
    """The recorded offer; volatile topics keep ``depth`` samples so a burst is not lost."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=topic.depth if topic.transient_local else max(depth, topic.depth),
        reliability=ReliabilityPolicy.RELIABLE if topic.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.transient_local else DurabilityPolicy.VOLATILE,
    )


class ReplayNode(Node):
    """One raw publisher per recorded topic (and /clock when the recording has none)."""

    def __init__(self, topics: dict[str, RecordedTopic], depth: int = 1000, ack_timeout_s: float = 0.0) -> None:
        super().__init__(NODE_NAME)
        self.ack_timeout = Duration(nanoseconds=int(ack_timeout_s * 1e9)) if ack_timeout_s > 0 else None
        self.unacknowledged = 0  # writer histories still unacknowledged after ack_timeout (samples may be lost)
        self.publishers_by_topic = {}
        self._history_depth: dict[str, int] = {}
        self._since_acked: dict[str, int] = {}  # samples published since the topic's readers last acknowledged all
        for topic, info in sorted(topics.items()):
            try:
                msg_class = import_message_type(info.type_name)
            except ImportError as exc:
                self.get_logger().error(f"not replaying {topic}: {exc}")
                continue
            profile = publisher_profile(info, depth)
            self.publishers_by_topic[topic] = self.create_publisher(msg_class, topic, profile)
            self._history_depth[topic], self._since_acked[topic] = profile.depth, 0
        self.own_clock = None
        if names.CLOCK not in topics:
            self.own_clock = self.create_publisher(Clock, names.CLOCK, 10)

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> None:
        if self.own_clock is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(int(log_time_ns), 1_000_000_000)
            self.own_clock.publish(msg)
        publisher = self.publishers_by_topic.get(topic)
        if publisher is None:
            return
        if self.ack_timeout is not None and self._since_acked[topic] >= self._history_depth[topic]:
            # the next sample replaces one a reader may still lack (best-effort writers answer at once)
            if not publisher.wait_for_all_acked(self.ack_timeout):
                self.unacknowledged += 1
            self._since_acked[topic] = 0
        publisher.publish(data)  # bytes: published as serialized, untouched
        self._since_acked[topic] += 1

    def wait_for_all_acked(self) -> None:
        """At the end: every topic's last samples acknowledged (or ack_timeout per topic)."""
        if self.ack_timeout is None:
            return
        for topic, publisher in self.publishers_by_topic.items():
            if self._since_acked[topic] and not publisher.wait_for_all_acked(self.ack_timeout):
                self.unacknowledged += 1

    def wait_for_subscriptions(self, topics: list[str], timeout: float) -> list[str]:
        """Topics among ``topics`` still without a subscriber after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            missing = [t for t in topics if self.count_subscribers(t) == 0]
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.1)


def _spin_live(path: Path, topics: dict[str, RecordedTopic], port: int, stop: threading.Event) -> threading.Thread:
    """The live view (and viz) nodes on an executor thread of this process."""
    from rclpy.parameter import Parameter

    from sar_common.ros.node_main import default_executor
    from sar_live_view.live_view_node import LiveViewNode
    from sar_live_view.viz_node import VizNode

    use_sim = Parameter("use_sim_time", Parameter.Type.BOOL, True)
    nodes = [LiveViewNode(parameter_overrides=[use_sim, Parameter("port", Parameter.Type.INTEGER, port)])]
    if names.UNDETECTED_GRID not in topics:
        uav_ids = sorted({t.split("/")[1] for t in topics if t.endswith("/" + names.ODOMETRY)})
        nodes.append(VizNode(parameter_overrides=[use_sim, Parameter("uav_ids", Parameter.Type.STRING_ARRAY,
                                                                     uav_ids or ["uav0"])]))
    executor = default_executor()
    for node in nodes:
        executor.add_node(node)

    def spin() -> None:
        try:
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        finally:
            for node in nodes:
                getattr(node, "close", lambda: None)()
                node.destroy_node()

    thread = threading.Thread(target=spin, name="live-view", daemon=True)
    thread.start()
    return thread


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    parser.add_argument("mcap", type=Path, help="recorded run: RUN/mission.mcap or the run folder")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor over the recorded time (0: no pacing)")
    parser.add_argument("--topics", nargs="*", default=None, help="replay only these topics")
    parser.add_argument("--live", action="store_true", help="serve the replay to Foxglove (live view node)")
    parser.add_argument("--live-port", type=int, default=8765, help="port of --live (0: any free port)")
    parser.add_argument("--qos-depth", type=int, default=1000, help="keep-last depth of volatile topics")
    parser.add_argument("--wait-for-subscription", nargs="*", default=[], metavar="TOPIC",
                        help=f"start once each TOPIC has a subscriber (at most {WAIT_TIMEOUT_S:.0f} s)")
    parser.add_argument("--wait-for-acks", type=float, default=0.0, metavar="MS",
                        help="after each message on a reliable topic, wait up to MS ms for its readers to "
                             "acknowledge it (lossless for slow readers; the pace follows them)")
    parser.add_argument("--linger", type=float, default=2.0,
                        help="wall s to stay up after the last message (reliable delivery, late latched readers)")
    args = parser.parse_args(argv)
    path = args.mcap / "mission.mcap" if args.mcap.is_dir() else args.mcap
    if args.rate < 0 or args.qos_depth < 1 or args.wait_for_acks < 0:
        print("replay: --rate and --wait-for-acks must be >= 0 and --qos-depth >= 1", file=sys.stderr)
        return 2
    try:
        topics = recorded_topics(path)
    except ReplayError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    if args.topics:
        unknown = sorted(set(args.topics) - set(topics))
        if unknown:
            print(f"replay: not in the recording: {', '.join(unknown)}", file=sys.stderr)
            return 2
        topics = {t: topics[t] for t in args.topics}
    # the project's profile, as the mission's nodes have it: its 0.1 s heartbeats bound the
    # --wait-for-acks waits (Fast DDS's default 3 s made a lossless replay crawl)
    with_default_profile(os.environ)
    rclpy.init()
    stop = threading.Event()
    live = None
    node = None
    try:
        node = ReplayNode(topics, args.qos_depth, args.wait_for_acks * 1e-3)
        if args.live:
            live = _spin_live(path, topics, args.live_port, stop)
        missing = node.wait_for_subscriptions(args.wait_for_subscription, WAIT_TIMEOUT_S)
        if missing:
            print(f"replay: no subscriber on {', '.join(missing)} after {WAIT_TIMEOUT_S:.0f} s; replaying anyway",
                  file=sys.stderr)
        elif args.wait_for_subscription:
            time.sleep(MATCH_SETTLE_S)
        total = sum(t.count for t in topics.values())
        print(f"[replay] {path}: {total} messages on {len(topics)} topics at {args.rate:g}x", flush=True)
        pacer = Pacer(args.rate)
        sent = 0
        for message in recorded_messages(path, set(topics)):
            if not pacer.wait(message.log_time_ns, rclpy.ok):
                break
            node.publish(message.topic, message.data, message.log_time_ns)
            sent += 1
        node.wait_for_all_acked()
        unacknowledged = f", {node.unacknowledged} not acknowledged in time" if node.ack_timeout else ""
        print(f"[replay] published {sent} of {total} messages{unacknowledged}", flush=True)
        end = time.monotonic() + args.linger
        while time.monotonic() < end and rclpy.ok():
            time.sleep(0.05)
        return 0 if sent == total else 1
    except KeyboardInterrupt:
        return 130
    finally:
        stop.set()
        if live is not None:
            live.join(timeout=5.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
