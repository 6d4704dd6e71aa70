"""Per-client bounded queues between the ROS graph and a live viewer (no rclpy, no SDK).

Messages are offered from the executor thread and never wait: each client that subscribes
to a topic has one bounded queue; when it is full the oldest message is dropped and
counted (per client and per topic), so a slow viewer loses messages instead of slowing
the mission. A sender thread takes the queues round-robin and hands each message to
``send(client, topic, data, log_time_ns)``.
"""
from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class ClientStats:
    """What one client was offered, sent and lost."""

    topics: set[str] = field(default_factory=set)
    subscriptions: int = 0     # subscribe requests so far (the topics held now are ``topics``)
    offered: int = 0
    sent: int = 0
    dropped: int = 0
    dropped_by_topic: dict[str, int] = field(default_factory=dict)


Sender = Callable[[int, str, bytes, int], None]


class ClientQueues:
    """Subscriptions and one bounded queue per client, drained by a sender thread."""

    def __init__(self, send: Sender, capacity: int = 200) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        self._send = send
        self._capacity = capacity
        self._lock = threading.Condition()
        self._queues: dict[int, deque[tuple[str, bytes, int]]] = {}
        self._stats: dict[int, ClientStats] = {}
        self._closed_stats: dict[int, ClientStats] = {}
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="live-view-sender", daemon=True)
        self._thread.start()

    # --- subscriptions (server listener threads) --------------------------------
    def subscribe(self, client: int, topic: str) -> None:
        with self._lock:
            self._queues.setdefault(client, deque())
            stats = self._stats.get(client) or self._closed_stats.pop(client, None) or ClientStats()
            self._stats[client] = stats
            stats.topics.add(topic)
            stats.subscriptions += 1

    def unsubscribe(self, client: int, topic: str) -> None:
        with self._lock:
            stats = self._stats.get(client)
            if stats is None:
                return
            stats.topics.discard(topic)
            queue = self._queues[client]
            kept = [item for item in queue if item[0] != topic]
            queue.clear()
            queue.extend(kept)
            if not stats.topics:  # the client left (or holds nothing): keep its counts for the status
                self._closed_stats[client] = self._stats.pop(client)
                del self._queues[client]

    def wanted_topics(self) -> set[str]:
        """Topics at least one client subscribes to."""
        with self._lock:
            return set().union(*(s.topics for s in self._stats.values())) if self._stats else set()

    # --- data (executor thread) ---------------------------------------------------
    def offer(self, topic: str, data: bytes, log_time_ns: int, only_client: int | None = None) -> None:
        """Queue ``data`` for every client subscribed to ``topic`` (or only ``only_client``)."""
        with self._lock:
            for client, stats in self._stats.items():
                if topic not in stats.topics or (only_client is not None and client != only_client):
                    continue
                queue = self._queues[client]
                stats.offered += 1
                if len(queue) >= self._capacity:
                    lost_topic = queue.popleft()[0]
                    stats.dropped += 1
                    stats.dropped_by_topic[lost_topic] = stats.dropped_by_topic.get(lost_topic, 0) + 1
                queue.append((topic, data, log_time_ns))
            self._lock.notify()

    def stats(self) -> dict[int, ClientStats]:
        """Copies of every client's counts, connected or gone."""
        with self._lock:
            everything = {**self._closed_stats, **self._stats}
            return {c: ClientStats(set(s.topics), s.subscriptions, s.offered, s.sent, s.dropped, dict(s.dropped_by_topic))
                    for c, s in everything.items()}

    def queued(self) -> int:
        with self._lock:
            return sum(len(q) for q in self._queues.values())

    # --- sender thread ------------------------------------------------------------
    def _next(self) -> tuple[int, str, bytes, int] | None:
        with self._lock:
            while not self._stop:
                for client, queue in self._queues.items():
                    if queue:
                        topic, data, stamp = queue.popleft()
                        self._stats[client].sent += 1
                        # round-robin: the client just served goes to the back
                        self._queues[client] = self._queues.pop(client)
                        return client, topic, data, stamp
                self._lock.wait(0.5)
            return None

    def _run(self) -> None:
        while True:
            item = self._next()
            if item is None:
                return
            self._send(*item)

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._lock.notify_all()
        self._thread.join(timeout=2.0)
