"""``live_view``: a Foxglove WebSocket server that streams every topic of the graph.

Every ``discovery_period`` (wall s) the node advertises each topic that has a publisher,
with its ``ros2msg`` definition (built by :mod:`mission_recorder.schemas`, as in the MCAP
files). It subscribes to a topic, as raw CDR, only while a client subscribes to it, so a
mission without viewers carries no extra subscription; the bytes go to the clients
untouched through bounded per-client queues (:mod:`sar_live_view.foxglove_server`). Latched
topics (every publisher transient local) are subscribed transient local, and their last
samples are given to each client that subscribes later. Every ``status_period`` the node
publishes its counts on ``/live_view/status`` and the simulated time to the clients.
"""
from __future__ import annotations

import sys
import time
from collections import deque
from functools import partial
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from mission_recorder.recorder_node import subscription_profile
from mission_recorder.schemas import MessageDefinitionSource, SchemaNotFoundError, import_message_type, \
    normalize_type_name
from mission_recorder.selection import OfferedQos, TopicFilter, adapt_request
from sar_common import names
from sar_common.ros import qos
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass
from sar_live_view.foxglove_server import LiveServer
from sar_live_view.node_config import LiveViewConfig

NODE_NAME = "live_view"


class LiveViewNode(Node):
    """Advertises the graph's topics over the Foxglove WebSocket protocol and forwards their bytes."""

    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((LiveViewConfig, ""),)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        c: LiveViewConfig = declare_dataclass(self, LiveViewConfig)
        host = c.host
        self._depth = c.qos_depth
        self._latched_depth = c.latched_cache
        try:
            self._filter = TopicFilter(list(c.topics_include or []), list(c.topics_exclude or []))
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
        self._definitions = MessageDefinitionSource()
        self._types: dict[str, str] = {}
        self._ignored: dict[str, str] = {}
        self._forwarding: dict[str, Any] = {}
        self._latched: dict[str, deque[tuple[bytes, int]]] = {}
        self._received = 0
        self._server = LiveServer(host, c.port, c.client_queue, c.sdk_backlog, on_subscribe=self._on_client_subscribe)
        self.port = self._server.port
        self._status_pub = self.create_publisher(DiagnosticStatus, names.LIVE_VIEW_STATUS, qos.RELIABLE)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(c.discovery_period, self._discover, clock=wall)
        self.create_timer(c.status_period, self._publish_status, clock=wall)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.port}")
        self._discover()

    def _stamp(self) -> int:
        now = self.get_clock().now().nanoseconds
        return now if now > 0 else time.time_ns()

    # --- graph -------------------------------------------------------------------
    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._types or topic in self._ignored:
                continue
            if not self._filter(topic):
                self._ignored[topic] = "filtered"
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue
            type_name = normalize_type_name(types[0])
            try:
                definition = self._definitions.full_text(type_name)
            except SchemaNotFoundError as exc:
                self._ignored[topic] = str(exc)
                self.get_logger().error(f"not offering {topic}: {exc}")
                continue
            self._types[topic] = type_name
            self._server.advertise(topic, type_name, definition)
        self._reconcile()

    def _reconcile(self) -> None:
        """Subscribe to the topics some client wants, and only to those."""
        wanted = self._server.queues.wanted_topics()
        for topic in sorted(wanted - set(self._forwarding)):
            if topic in self._types:
                self._subscribe(topic)
        for topic in sorted(set(self._forwarding) - wanted):
            self.destroy_subscription(self._forwarding.pop(topic))
            self._latched.pop(topic, None)

    def _subscribe(self, topic: str) -> None:
        type_name = self._types[topic]
        infos = [i for i in self.get_publishers_info_by_topic(topic) if normalize_type_name(i.topic_type) == type_name]
        request = adapt_request(topic, [OfferedQos.from_profile(i.qos_profile) for i in infos], self._depth)
        try:
            msg_class = import_message_type(type_name)
        except ImportError as exc:
            self._ignored[topic] = str(exc)
            self.get_logger().error(f"not forwarding {topic}: {exc}")
            return
        if request.transient_local:
            self._latched[topic] = deque(maxlen=self._latched_depth)
        self._forwarding[topic] = self.create_subscription(
            msg_class, topic, partial(self._on_message, topic), subscription_profile(request), raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
        )

    # --- data --------------------------------------------------------------------
    def _on_message(self, topic: str, data: bytes) -> None:
        stamp = self._stamp()
        self._received += 1
        cache = self._latched.get(topic)
        if cache is not None:
            cache.append((data, stamp))
        self._server.offer(topic, data, stamp)

    def _on_client_subscribe(self, client: int, topic: str) -> None:
        # (SDK thread) a late client of a latched topic gets its last samples now
        cache = self._latched.get(topic)
        for data, stamp in list(cache or ()):
            self._server.offer(topic, data, stamp, only_client=client)

    def _publish_status(self) -> None:
        now = self.get_clock().now()
        if now.nanoseconds > 0:
            self._server.broadcast_time(now.nanoseconds)
        stats = self._server.stats()
        outbox = self._server.outbox_warnings.snapshot()
        msg = DiagnosticStatus()
        msg.name = NODE_NAME
        msg.hardware_id = f"ws:{self.port}"
        dropped = sum(s.dropped for s in stats.values())
        msg.level = DiagnosticStatus.WARN if dropped or outbox else DiagnosticStatus.OK
        msg.message = f"{sum(1 for s in stats.values() if s.topics)} client(s), {dropped} dropped"
        values = {
            "port": self.port,
            "advertised": len(self._server.advertised()),
            "subscribed_topics": len(self._forwarding),
            "received": self._received,
            "queued": self._server.queues.queued(),
            "dropped": dropped,
            "sdk_outbox_full_warnings": sum(outbox.values()),
        }
        for client, s in sorted(stats.items()):
            values[f"client{client}.topics"] = len(s.topics)
            values[f"client{client}.subscriptions"] = s.subscriptions
            values[f"client{client}.offered"] = s.offered
            values[f"client{client}.sent"] = s.sent
            values[f"client{client}.dropped"] = s.dropped
        msg.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self._status_pub.publish(msg)

    def close(self) -> None:
        self._server.stop()


def main(args: list[str] | None = None) -> int:
    return run_node(LiveViewNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
