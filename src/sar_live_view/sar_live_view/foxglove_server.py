"""The Foxglove WebSocket server of the live view, on the ``foxglove-sdk`` package (no rclpy).

Each ROS topic is one channel: schema encoding ``ros2msg`` (the definition text rosbag2
writes into MCAP files), message encoding ``cdr``; the CDR bytes are forwarded untouched,
as foxglove_bridge does. Messages reach a client through its bounded queue
(:class:`sar_live_view.stream.ClientQueues`, drops counted here) and then the SDK's own
per-client outbox (``message_backlog_size`` messages); the SDK drops the oldest there when a
client does not read, and says so in a warning per episode, which is counted per client
address (the SDK does not report how many it dropped).
"""
from __future__ import annotations

import logging
import re
import threading
from collections.abc import Callable
from typing import Any

import foxglove
from foxglove import Channel, Schema
from foxglove.websocket import Capability

from sar_live_view.stream import ClientQueues, ClientStats

SDK_LOGGER = "foxglove"
_OUTBOX_FULL = re.compile(r"outbox for client (\S+) full")


class OutboxWarnings(logging.Handler):
    """Counts the SDK's 'outbox for client ADDR full' warnings per client address."""

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self._lock_counts = threading.Lock()
        self.counts: dict[str, int] = {}

    def emit(self, record: logging.LogRecord) -> None:
        match = _OUTBOX_FULL.search(record.getMessage())
        if match:
            with self._lock_counts:
                self.counts[match.group(1)] = self.counts.get(match.group(1), 0) + 1

    def snapshot(self) -> dict[str, int]:
        with self._lock_counts:
            return dict(self.counts)


class LiveServer:
    """Channels per topic, client subscriptions, and the sender from the queues to the SDK."""

    def __init__(
        self,
        host: str = "0.0.0.0",
        port: int = 8765,
        queue_capacity: int = 200,
        backlog: int = 64,
        name: str = "uav_sar live view",
        on_subscribe: Callable[[int, str], None] | None = None,
    ) -> None:
        self._channels: dict[str, Channel] = {}
        self._lock = threading.Lock()
        self._on_subscribe = on_subscribe
        self.queues = ClientQueues(self._send, queue_capacity)
        self.outbox_warnings = OutboxWarnings()
        sdk_logger = logging.getLogger(SDK_LOGGER)
        sdk_logger.addHandler(self.outbox_warnings)
        sdk_logger.setLevel(logging.INFO)
        try:
            foxglove.set_log_level(logging.INFO)  # routes the SDK's own log records to Python logging
        except Exception:  # noqa: BLE001 - only the first call takes effect; a later one may refuse
            pass
        self._server = foxglove.start_server(
            name=name, host=host, port=port, server_listener=self, capabilities=[Capability.Time],
            supported_encodings=["cdr"], message_backlog_size=backlog,
        )

    @property
    def port(self) -> int:
        return self._server.port

    def advertised(self) -> set[str]:
        with self._lock:
            return set(self._channels)

    def advertise(self, topic: str, type_name: str, definition: str) -> None:
        """Offer ``topic`` to clients (``type_name`` as ``pkg/msg/Type``, its ros2msg text)."""
        with self._lock:
            if topic in self._channels:
                return
            self._channels[topic] = Channel(
                topic, message_encoding="cdr",
                schema=Schema(name=type_name, encoding="ros2msg", data=definition.encode("utf-8")),
            )

    def offer(self, topic: str, data: bytes, log_time_ns: int, only_client: int | None = None) -> None:
        self.queues.offer(topic, data, log_time_ns, only_client)

    def broadcast_time(self, ns: int) -> None:
        self._server.broadcast_time(int(ns))

    def stats(self) -> dict[int, ClientStats]:
        return self.queues.stats()

    def _send(self, client: int, topic: str, data: bytes, log_time_ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=int(log_time_ns), sink_id=client)

    # --- foxglove.websocket.ServerListener ------------------------------------------
    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.queues.subscribe(int(client.id), str(channel.topic))
        if self._on_subscribe is not None:
            self._on_subscribe(int(client.id), str(channel.topic))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.queues.unsubscribe(int(client.id), str(channel.topic))

    def stop(self) -> None:
        self.queues.close()
        self._server.stop()
        logging.getLogger(SDK_LOGGER).removeHandler(self.outbox_warnings)
