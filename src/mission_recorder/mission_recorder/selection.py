"""Which topics to record, and with which QoS to subscribe to them (no rclpy here).

QoS enums are the rmw integers (``rmw_qos_*_policy_t``), which rclpy's policy enums
share: history 1 keep_last, 2 keep_all, 3 unknown; reliability 1 reliable, 2 best_effort;
durability 1 transient_local, 2 volatile; liveliness 1 automatic, 3 manual_by_topic.
Durations are integer nanoseconds; infinite is ``2**63 - 1`` (``RMW_DURATION_INFINITE``).
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

RELIABILITY_RELIABLE = 1
RELIABILITY_BEST_EFFORT = 2
DURABILITY_TRANSIENT_LOCAL = 1
DURABILITY_VOLATILE = 2
DURATION_INFINITE_NS = 2**63 - 1


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS, as rosbag2 stores it in ``offered_qos_profiles``."""

    history: int
    depth: int
    reliability: int
    durability: int
    deadline_ns: int = DURATION_INFINITE_NS
    lifespan_ns: int = DURATION_INFINITE_NS
    liveliness: int = 1
    liveliness_lease_duration_ns: int = DURATION_INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    @classmethod
    def from_profile(cls, profile: Any) -> OfferedQos:
        """The record of rclpy's view of a publisher's QoS (an rclpy.qos.QoSProfile)."""
        return cls(
            history=int(profile.history),
            depth=int(profile.depth),
            reliability=int(profile.reliability),
            durability=int(profile.durability),
            deadline_ns=int(profile.deadline.nanoseconds),
            lifespan_ns=int(profile.lifespan.nanoseconds),
            liveliness=int(profile.liveliness),
            liveliness_lease_duration_ns=int(profile.liveliness_lease_duration.nanoseconds),
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )


@dataclass(frozen=True)
class RequestedQos:
    """What the recorder asks for on one topic (keep-last ``depth``)."""

    reliable: bool
    transient_local: bool
    depth: int
    warnings: tuple[str, ...] = ()


def adapt_request(topic: str, offers: Sequence[OfferedQos], depth: int) -> RequestedQos:
    """Subscription QoS compatible with every publisher of ``topic`` (rosbag2's rule).

    Reliable only if every publisher is reliable (a reliable request does not match a
    best-effort offer). Transient-local only if every publisher offers it: a
    transient-local request does not match a volatile publisher, so on a mixed topic
    the recorder stays volatile, keeps every publisher and misses only the latched
    samples sent before it joined (a warning says so).
    """
    if depth < 1:
        raise ValueError(f"subscription depth must be >= 1, got {depth}")
    if not offers:
        return RequestedQos(True, False, depth, (f"{topic}: no publishers, subscribing reliable/volatile",))
    reliable = [o.reliability == RELIABILITY_RELIABLE for o in offers]
    latched = [o.durability == DURABILITY_TRANSIENT_LOCAL for o in offers]
    warnings: list[str] = []
    if any(reliable) and not all(reliable):
        warnings.append(
            f"{topic}: some but not all publishers are reliable; subscribing best effort "
            "so that every publisher is heard (messages of reliable publishers may drop)"
        )
    if any(latched) and not all(latched):
        warnings.append(
            f"{topic}: some but not all publishers are transient local; subscribing volatile "
            "so that every publisher is heard (their earlier latched samples are not recorded)"
        )
    return RequestedQos(all(reliable), all(latched), depth, tuple(warnings))


def is_compatible(request: RequestedQos, offer: OfferedQos) -> bool:
    """Whether a publisher with ``offer`` matches a subscription made with ``request``."""
    if request.reliable and offer.reliability != RELIABILITY_RELIABLE:
        return False
    if request.transient_local and offer.durability != DURABILITY_TRANSIENT_LOCAL:
        return False
    return True


def _duration_yaml(name: str, ns: int) -> list[str]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return [f"  {name}:", f"    sec: {sec}", f"    nsec: {nsec}"]


def offered_qos_yaml(offers: Sequence[OfferedQos]) -> str:
    """``offered_qos_profiles`` text as rosbag2 (metadata version <= 8) writes it.

    A YAML list, one map per publisher, keys in rosbag2's order, enums as integers,
    durations as ``{sec, nsec}`` (infinite = 9223372036 s 854775807 ns), no trailing
    newline (yaml-cpp's ``Dump``). Empty for a topic without publishers.
    """
    lines: list[str] = []
    for o in offers:
        lines.append(f"- history: {int(o.history)}")
        lines.append(f"  depth: {int(o.depth)}")
        lines.append(f"  reliability: {int(o.reliability)}")
        lines.append(f"  durability: {int(o.durability)}")
        lines += _duration_yaml("deadline", o.deadline_ns)
        lines += _duration_yaml("lifespan", o.lifespan_ns)
        lines.append(f"  liveliness: {int(o.liveliness)}")
        lines += _duration_yaml("liveliness_lease_duration", o.liveliness_lease_duration_ns)
        lines.append(f"  avoid_ros_namespace_conventions: {'true' if o.avoid_ros_namespace_conventions else 'false'}")
    return "\n".join(lines)


def compile_patterns(name: str, patterns: Sequence[str]) -> list[re.Pattern[str]]:
    """Compile a list of regular expressions, naming the bad one on error."""
    compiled = []
    for pattern in patterns:
        if not isinstance(pattern, str):
            raise ValueError(f"{name}: {pattern!r} is not a string")
        try:
            compiled.append(re.compile(pattern))
        except re.error as exc:
            raise ValueError(f"{name}: invalid regular expression {pattern!r}: {exc}") from exc
    return compiled


class TopicFilter:
    """Include/exclude by regular expressions, each matched against the whole topic name.

    Full matches, as rosbag2's ``--regex`` / ``--exclude-regex``: ``/uav0/.*`` selects
    every topic of uav0, ``/rosout`` only ``/rosout``. An empty include list selects
    every topic; exclusion wins over inclusion.
    """

    def __init__(self, include: Sequence[str] = (".*",), exclude: Sequence[str] = ()) -> None:
        self.include = compile_patterns("topics_include", [p for p in include if p != ""])
        self.exclude = compile_patterns("topics_exclude", [p for p in exclude if p != ""])

    def __call__(self, topic: str) -> bool:
        if any(p.fullmatch(topic) for p in self.exclude):
            return False
        return not self.include or any(p.fullmatch(topic) for p in self.include)
