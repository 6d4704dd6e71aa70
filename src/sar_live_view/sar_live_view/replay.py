"""Reading a recorded run for replay, and pacing it (no rclpy).

The channels' QoS comes from the ``offered_qos_profiles`` the recorder stored (rosbag2's
YAML): a topic is replayed transient local (latched) when every recorded publisher offered
it, reliable when every one was reliable. Messages come in log-time order (the order
``ros2 bag play`` uses); :class:`Pacer` maps log time to wall time at a rate factor.
"""
from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.reader import make_reader

from mission_recorder.mcap_writer import QOS_METADATA_KEY
from mission_recorder.selection import DURABILITY_TRANSIENT_LOCAL, RELIABILITY_RELIABLE


class ReplayError(ValueError):
    """The recording cannot be replayed (missing, unreadable, or not a ROS 2 CDR recording)."""


@dataclass(frozen=True)
class RecordedTopic:
    topic: str
    type_name: str       # pkg/msg/Type
    reliable: bool
    transient_local: bool
    depth: int           # largest keep-last depth offered (1 when unknown)
    count: int           # messages of the topic in the file


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    data: bytes
    log_time_ns: int


def _qos(metadata: dict[str, str]) -> tuple[bool, bool, int]:
    text = metadata.get(QOS_METADATA_KEY, "")
    try:
        offers = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        offers = []
    if not isinstance(offers, list) or not offers:
        return True, False, 1
    reliable = all(int(o.get("reliability", 0)) == RELIABILITY_RELIABLE for o in offers)
    latched = all(int(o.get("durability", 0)) == DURABILITY_TRANSIENT_LOCAL for o in offers)
    depth = max(int(o.get("depth", 1) or 1) for o in offers)
    return reliable, latched, max(depth, 1)


def _open(path: Path):
    if not path.is_file():
        raise ReplayError(f"{path}: no such recording")
    handle = open(path, "rb")
    try:
        reader = make_reader(handle)
        summary = reader.get_summary()
    except Exception as exc:  # noqa: BLE001 - the mcap library raises several kinds
        handle.close()
        raise ReplayError(f"{path}: not a readable indexed MCAP file ({exc}); run mcap_recover on it") from exc
    if summary is None:
        handle.close()
        raise ReplayError(f"{path}: MCAP file without a summary; run mcap_recover on it")
    return handle, reader, summary


def recorded_topics(path: Path | str) -> dict[str, RecordedTopic]:
    """The topics of a recording with their type, QoS and message count."""
    path = Path(path)
    handle, _, summary = _open(path)
    with handle:
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        topics = {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            if channel.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
                raise ReplayError(f"{path}: channel {channel.topic} is not ROS 2 CDR "
                                  f"({channel.message_encoding}, {schema.encoding if schema else 'no schema'})")
            reliable, latched, depth = _qos(dict(channel.metadata))
            topics[channel.topic] = RecordedTopic(channel.topic, schema.name, reliable, latched, depth,
                                                  int(counts.get(channel.id, 0)))
    return topics


def recorded_messages(path: Path | str, topics: set[str] | None = None) -> Iterator[RecordedMessage]:
    """Every message (of ``topics``, or all) in log-time order."""
    handle, reader, _ = _open(Path(path))
    with handle:
        for _, channel, message in reader.iter_messages(topics=sorted(topics) if topics else None,
                                                        log_time_order=True):
            yield RecordedMessage(channel.topic, bytes(message.data), int(message.log_time))


class Pacer:
    """Wall deadline of each log time: ``start + (log - first_log) / rate``; rate 0 = as fast as possible."""

    def __init__(self, rate: float, clock=time.monotonic, sleep=time.sleep) -> None:
        if not rate >= 0:
            raise ValueError(f"replay rate must be >= 0, got {rate}")
        self.rate = rate
        self._clock, self._sleep = clock, sleep
        self._first_log: int | None = None
        self._start = 0.0

    def deadline(self, log_time_ns: int) -> float:
        if self._first_log is None:
            self._first_log, self._start = log_time_ns, self._clock()
        if self.rate == 0:
            return self._start
        return self._start + (log_time_ns - self._first_log) * 1e-9 / self.rate

    def wait(self, log_time_ns: int, keep_going=lambda: True) -> bool:
        """Sleep until the message's deadline (in short steps while ``keep_going()``)."""
        target = self.deadline(log_time_ns)
        while keep_going():
            left = target - self._clock()
            if left <= 0:
                return True
            self._sleep(min(left, 0.05))
        return False
