"""Subscribes raw to the given topics of a recording (its recorded types and QoS) and writes, per
message received, ``{"topic", "sha"}`` (sha256 of the CDR bytes) as a JSON line; exits when every
topic has delivered as many messages as the recording holds, or once nothing has come for
IDLE_EXIT_S (so a short topic shows up as a count, not as a hung listener).

Once each of its subscriptions has matched a publisher (its side of the discovery, which
can lag the publisher's), it subscribes to READY_TOPIC: a replay told to wait for a
subscriber there starts only when no early message can fall between the two sides."""
import hashlib
import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty

from mission_recorder.schemas import import_message_type
from sar_live_view.replay import recorded_topics


READY_TOPIC = "/replay_test/listener_ready"
MATCH_TIMEOUT_S = 120.0
FIRST_MESSAGE_TIMEOUT_S = 120.0
IDLE_EXIT_S = 20.0


def main() -> int:
    mcap, out_path, topics = sys.argv[1], sys.argv[2], sys.argv[3:]
    recorded = recorded_topics(mcap)
    rclpy.init()
    node = rclpy.create_node("replay_test_listener")
    counts = {t: 0 for t in topics}
    subscriptions = []
    out = open(out_path, "w", encoding="utf-8")

    last_message = [None]

    def callback(topic, data):
        last_message[0] = time.monotonic()
        counts[topic] += 1
        out.write(json.dumps({"topic": topic, "sha": hashlib.sha256(data).hexdigest()}) + "\n")

    for topic in topics:
        info = recorded[topic]
        profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                             reliability=ReliabilityPolicy.RELIABLE if info.reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if info.transient_local
                             else DurabilityPolicy.VOLATILE)
        subscriptions.append(node.create_subscription(import_message_type(info.type_name), topic,
                                                      lambda data, t=topic: callback(t, data), profile, raw=True))
    matched_by = time.monotonic() + MATCH_TIMEOUT_S
    while time.monotonic() < matched_by and any(sub.get_publisher_count() == 0 for sub in subscriptions):
        rclpy.spin_once(node, timeout_sec=0.05)
    node.create_subscription(Empty, READY_TOPIC, lambda _msg: None, 1)
    first_by = time.monotonic() + FIRST_MESSAGE_TIMEOUT_S

    def waiting() -> bool:
        now = time.monotonic()
        return now < first_by if last_message[0] is None else now < last_message[0] + IDLE_EXIT_S

    while waiting() and any(counts[t] < recorded[t].count for t in topics):
        rclpy.spin_once(node, timeout_sec=0.1)
    out.close()
    print(counts, {t: recorded[t].count for t in topics}, flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
