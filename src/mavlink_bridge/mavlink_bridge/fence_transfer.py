"""The autopilot fence transfer over the session's link (no ROS): fence-type mission
messages in and out, one transfer at a time, for :func:`mavlink_bridge.fence.upload` and
:func:`mavlink_bridge.fence.download` (MAVSDK's geofence / mission_raw plugins)."""
from __future__ import annotations

import queue
import threading
from typing import Sequence

from mavlink_bridge import fence as fence_mod
from mavlink_bridge.session_types import Channel

# The mission-protocol messages an autopilot answers a transfer with.
MISSION_MESSAGES = frozenset(
    ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT"))


class FenceTransfer:
    """Uploads and downloads the fence through ``channel``; :meth:`on_message` (the I/O
    thread) queues the autopilot's fence-type mission messages for the transfer."""

    def __init__(self, channel: Channel, source_system: int, timeout: float, retries: int) -> None:
        self._channel = channel
        self._source_system = source_system
        self._timeout = timeout
        self._retries = retries
        self._rx: queue.Queue = queue.Queue()
        self._lock = threading.Lock()  # one transfer at a time: the answers carry no transfer id

    def upload(self, items: Sequence[fence_mod.FenceItem], timeout: float | None = None) -> None:
        """Upload fence items (MAV_MISSION_TYPE_FENCE); FenceError on failure."""
        with self._lock:
            fence_mod.upload(self._link(), items, timeout or self._timeout, self._retries,
                             self._channel.clock)

    def download(self, timeout: float | None = None) -> list:
        with self._lock:
            return fence_mod.download(self._link(), timeout or self._timeout, self._retries,
                                      self._channel.clock)

    def on_message(self, msg) -> None:
        """Any message from the autopilot (I/O thread): keeps the fence-type mission
        messages addressed to us (or to everyone)."""
        if (msg.get_type() in MISSION_MESSAGES
                and getattr(msg, "mission_type", 0) == fence_mod.MISSION_TYPE
                and getattr(msg, "target_system", 0) in (0, self._source_system)):
            self._rx.put(msg)

    def _link(self) -> "_MissionLink":
        peer = self._channel.peer()
        if peer is None:
            raise fence_mod.FenceError("no heartbeat from the autopilot")
        while not self._rx.empty():  # answers to an earlier, abandoned transfer
            self._rx.get_nowait()
        return _MissionLink(self._channel, peer, self._rx)


class _MissionLink:
    """A fence_mod.MissionLink: fence-type mission messages to the autopilot ``peer`` and
    its answers from ``rx``."""

    def __init__(self, channel: Channel, peer: tuple[int, int], rx: queue.Queue) -> None:
        self._channel = channel
        self._ts, self._tc = peer
        self._rx = rx

    def send_count(self, count: int) -> None:
        self._channel.send(lambda mav: mav.mission_count_send(self._ts, self._tc, count, fence_mod.MISSION_TYPE))

    def send_item(self, seq: int, item: fence_mod.FenceItem) -> None:
        self._channel.send(lambda mav: mav.mission_item_int_send(
            self._ts, self._tc, seq, fence_mod.FRAME, item.command, 0, 1, float(item.vertex_count),
            float(item.group), 0.0, 0.0, item.lat_e7, item.lon_e7, 0.0, fence_mod.MISSION_TYPE))

    def send_request_list(self) -> None:
        self._channel.send(lambda mav: mav.mission_request_list_send(self._ts, self._tc, fence_mod.MISSION_TYPE))

    def send_request(self, seq: int) -> None:
        self._channel.send(lambda mav: mav.mission_request_int_send(self._ts, self._tc, seq, fence_mod.MISSION_TYPE))

    def send_ack(self, result: int) -> None:
        self._channel.send(lambda mav: mav.mission_ack_send(self._ts, self._tc, result, fence_mod.MISSION_TYPE))

    def receive(self, timeout: float):
        if not self._channel.link_up():
            return None
        try:
            return self._rx.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None
