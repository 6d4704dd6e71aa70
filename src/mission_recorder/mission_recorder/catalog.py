"""The recorder's view of the graph's topics (no rclpy here): which are recorded (and with
which request), which are ignored (and why), what a new topic's channel holds, and which
later publishers the recording subscription cannot hear.

Publishers are rclpy's ``TopicEndpointInfo`` (read here through ``topic_type``,
``topic_type_hash`` and ``qos_profile`` only) or anything with those attributes.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from mission_recorder.selection import OfferedQos, RequestedQos, TopicFilter, is_compatible

# The reason kept for a topic the include/exclude filters reject.
FILTERED = "filtered"
# What a discovery pass does with a topic (:meth:`TopicCatalog.triage`).
SKIP, CHECK, NEW = "skip", "check", "new"
# Type hashes rosbag2 understands; anything else is left out of the channel.
TYPE_HASH_PREFIX = "RIHS01_"


@dataclass(frozen=True)
class ChannelPlan:
    """What a newly discovered topic is recorded as: its publishers of the recorded type."""

    type_name: str
    offers: tuple[OfferedQos, ...]
    type_hash: str | None             # None: not a hash the file may carry
    warning: str | None = None        # the topic carries several types


def plan_channel(topic: str, types: Sequence[str], publishers: Sequence[Any]) -> ChannelPlan:
    """The channel of ``topic`` (its graph types ``types``) from its ``publishers`` (at least
    one): the first publisher's type, and the offers of those that publish it."""
    type_name = publishers[0].topic_type
    warning = None
    if len(set(types)) > 1:
        warning = f"{topic} carries several types {list(types)}; recording {type_name} only"
    same_type = [p for p in publishers if p.topic_type == type_name]
    type_hash = str(same_type[0].topic_type_hash)
    return ChannelPlan(
        type_name,
        tuple(OfferedQos.from_profile(p.qos_profile) for p in same_type),
        type_hash if type_hash.startswith(TYPE_HASH_PREFIX) else None,
        warning,
    )


def recording_text(topic: str, type_name: str, request: RequestedQos, publishers: int) -> str:
    """The log line of a topic whose recording starts."""
    return (f"recording {topic} [{type_name}] ({'reliable' if request.reliable else 'best effort'}, "
            f"{'transient local' if request.transient_local else 'volatile'}, {publishers} publisher(s))")


class TopicCatalog:
    """Recorded topics (with their subscription and request), ignored ones (with the reason),
    and the incompatible publishers already reported."""

    def __init__(self, topic_filter: TopicFilter) -> None:
        self.filter = topic_filter
        self.recording: dict[str, tuple[Any, RequestedQos]] = {}
        self.ignored: dict[str, str] = {}
        self._warned: set[tuple[str, str]] = set()

    def is_candidate(self, topic: str) -> bool:
        """Selected by the filters and neither recorded nor ignored yet."""
        return topic not in self.recording and topic not in self.ignored and self.filter(topic)

    def triage(self, topic: str) -> str:
        """SKIP (ignored, now or before), CHECK (recorded: look at its publishers) or NEW."""
        if topic in self.ignored:
            return SKIP
        if topic in self.recording:
            return CHECK
        if not self.filter(topic):
            self.ignored[topic] = FILTERED
            return SKIP
        return NEW

    def record(self, topic: str, subscription: Any, request: RequestedQos) -> None:
        self.recording[topic] = (subscription, request)

    def ignore(self, topic: str, reason: str) -> str:
        """Never record ``topic``; the error line to log."""
        self.ignored[topic] = reason
        return f"not recording {topic}: {reason}"

    def incompatible(self, topic: str, publishers: Iterable[tuple[str, str, Any]]) -> list[str]:
        """Warnings for the publishers of recorded ``topic``, each (endpoint id, node path,
        QoS profile), that its subscription cannot hear; each publisher once."""
        request = self.recording[topic][1]
        warnings = []
        for endpoint, node, profile in publishers:
            key = (topic, endpoint)
            if key in self._warned or is_compatible(request, OfferedQos.from_profile(profile)):
                continue
            self._warned.add(key)
            warnings.append(
                f"{topic}: publisher {node} offers QoS incompatible with the recording subscription "
                "(subscribed when the topic first appeared); its messages are not recorded")
        return warnings
