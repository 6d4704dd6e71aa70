"""``mcap_recorder``: records every topic of the run to one ROS 2 MCAP file.

Every ``discovery_period`` (wall time) the node lists the graph's topics and subscribes,
as raw CDR, to each new one that passes the include/exclude filters and has at least
one publisher, with a QoS matching the publishers' offers (:mod:`mission_recorder.selection`).
Receive stamps: :mod:`mission_recorder.stamps`; missed samples, counted and written as the
metadata record ``recording_losses`` on close: :mod:`mission_recorder.losses` (whoever stops
a recording must first let the writers' reliable repairs finish:
``Publisher.wait_for_all_acked``). Every ``flush_period`` (wall time) the open chunk is
written and fsynced. SIGINT, SIGTERM and rclpy shutdown close the file cleanly; after
SIGKILL run ``mcap_recover`` on it. The MCAP logic is :mod:`mission_recorder.mcap_writer`.
"""
from __future__ import annotations

import os
import sys
import time
from functools import partial
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sar_common.ros.node_main import run_node, with_message_info
from sar_common.ros.params import ParameterError, declare_dataclass

from mission_recorder.losses import SequenceGapCounter, close_report
from mission_recorder.mcap_writer import RunWriter
from mission_recorder.node_config import RecorderNodeConfig, metadata_records, output_path
from mission_recorder.schemas import SchemaNotFoundError, import_message_type
from mission_recorder.selection import (
    OfferedQos, RequestedQos, TopicFilter, adapt_request, is_compatible, offered_qos_yaml)
from mission_recorder.stamps import ClockWatch, PreClockBuffer

NODE_NAME = "mcap_recorder"
# On stop, keep taking delivered messages until the graph is quiet (bounded).
DRAIN_TIMEOUT_S = 5.0
DRAIN_QUIET_S = 0.3
# Messages taken from one topic per executor callback, beyond the first (others get their turn).
BATCH_LIMIT = 64
# Metadata record with the count of missed samples per topic (and in all, "total").
LOSSES_METADATA_NAME = "recording_losses"


def offered_from_profile(profile: QoSProfile) -> OfferedQos:
    """rclpy's view of a publisher's QoS -> the plain record stored in the file."""
    return OfferedQos.from_profile(profile)


def subscription_profile(request: RequestedQos) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=request.depth,
        reliability=ReliabilityPolicy.RELIABLE if request.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if request.transient_local else DurabilityPolicy.VOLATILE,
    )


class McapRecorderNode(Node):
    """Discovers topics, subscribes raw, and hands the bytes to a :class:`RunWriter`."""

    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((RecorderNodeConfig, ""),)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        c: RecorderNodeConfig = declare_dataclass(self, RecorderNodeConfig)
        output, chunk_size, compression, buffer_mb = c.output, c.chunk_size, c.compression, c.pre_clock_buffer_mb
        self._flush_period = c.flush_period
        self._discovery_period = c.discovery_period
        self._depth = c.qos_depth
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        try:
            records = metadata_records(c.metadata)
            # an empty list on the command line or in YAML arrives as "not set" (None)
            self._filter = TopicFilter(list(c.topics_include or []), list(c.topics_exclude or []))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        output = output_path(output, time.gmtime())
        self._writer = RunWriter(
            output,
            chunk_size=chunk_size,
            compression=compression,
            overwrite=c.overwrite,
            ros_distro=os.environ.get("ROS_DISTRO", "jazzy"),
        )
        for name, entries in records.items():
            self._writer.add_metadata(name, entries)
        self.output = output
        self._recording: dict[str, tuple[Any, RequestedQos]] = {}
        self._ignored: dict[str, str] = {}
        self._warned: set[tuple[str, str]] = set()
        self._gaps = SequenceGapCounter()
        self._pending = PreClockBuffer(int(buffer_mb * 1e6))
        self._clock_watch = ClockWatch()
        self._closed = False
        self._batching: bool | None = None
        self.failed = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.context.on_shutdown(self.close)
        self.create_timer(self._discovery_period, self._discover, clock=self._wall)
        self.create_timer(self._flush_period, self._flush, clock=self._wall)
        self.get_logger().info(
            f"recording to {output} (flush every {self._flush_period:g} s, {compression} chunks of "
            f"{chunk_size} B, {'simulated' if self._use_sim_time else 'system'} time)"
        )
        self._discover()

    # --- discovery ------------------------------------------------------------
    def _discover(self) -> None:
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._ignored:
                continue
            if topic in self._recording:
                self._check_new_publishers(topic)
                continue
            if not self._filter(topic):
                self._ignored[topic] = "filtered"
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # nothing to record yet; its offered QoS is unknown until a publisher appears
            self._start_recording(topic, types, infos)

    def unrecorded_topics(self) -> list[str]:
        """Published topics the filter selects that are not recorded yet (until the next discovery)."""
        return [topic for topic, _ in self.get_topic_names_and_types()
                if topic not in self._recording and topic not in self._ignored and self._filter(topic)
                and self.get_publishers_info_by_topic(topic)]

    def _start_recording(self, topic: str, types: list[str], infos: list[Any]) -> None:
        type_name = infos[0].topic_type
        if len(set(types)) > 1:
            self.get_logger().warning(f"{topic} carries several types {types}; recording {type_name} only")
        same_type = [i for i in infos if i.topic_type == type_name]
        offers = [offered_from_profile(i.qos_profile) for i in same_type]
        try:
            msg_class = import_message_type(type_name)
        except (ImportError, SchemaNotFoundError) as exc:
            self._ignore(topic, f"cannot load Python type {type_name}: {exc}")
            return
        request = adapt_request(topic, offers, self._depth)
        type_hash = str(same_type[0].topic_type_hash)
        try:
            self._writer.add_channel(
                topic, type_name, offered_qos_yaml(offers), type_hash if type_hash.startswith("RIHS01_") else None
            )
        except SchemaNotFoundError as exc:
            self._ignore(topic, f"no message definition for {type_name}: {exc}")
            return
        for warning in request.warnings:
            self.get_logger().warning(warning)
        # No default QoS-event handlers: _check_new_publishers already reports incompatible
        # publishers, and each handler is one more entity in every executor wait.
        subscription = self.create_subscription(
            msg_class, topic, with_message_info(partial(self._on_message, topic)), subscription_profile(request), raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
        )
        self._recording[topic] = (subscription, request)
        self.get_logger().info(
            f"recording {topic} [{type_name}] ({'reliable' if request.reliable else 'best effort'}, "
            f"{'transient local' if request.transient_local else 'volatile'}, {len(offers)} publisher(s))"
        )

    def _ignore(self, topic: str, reason: str) -> None:
        self._ignored[topic] = reason
        self.get_logger().error(f"not recording {topic}: {reason}")

    def _check_new_publishers(self, topic: str) -> None:
        _, request = self._recording[topic]
        for info in self.get_publishers_info_by_topic(topic):
            key = (topic, bytes(info.endpoint_gid).hex())
            if key in self._warned or is_compatible(request, offered_from_profile(info.qos_profile)):
                continue
            self._warned.add(key)
            self.get_logger().warning(
                f"{topic}: publisher {info.node_namespace.rstrip('/')}/{info.node_name} offers QoS "
                "incompatible with the recording subscription (subscribed when the topic first "
                "appeared); its messages are not recorded"
            )

    # --- data -----------------------------------------------------------------
    def _log_time(self) -> int | None:
        """Receive stamp in ns, or None while simulated time has not started."""
        now = self.get_clock().now().nanoseconds
        if self._use_sim_time and now <= 0:
            return None
        return now

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if self._closed:
            return
        subscription = self._recording[topic][0]
        self._record(topic, subscription, data, info)
        if not self._take_batches():
            return
        # Take what else is queued on this topic now: one wait-set executor cycle per message
        # costs more than the message itself, and a backlog is exactly when that matters.
        for _ in range(BATCH_LIMIT):
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if taken is None:
                break
            self._record(topic, subscription, taken[0], taken[1])

    def _take_batches(self) -> bool:
        """Whether a callback takes the rest of its topic's queue itself: with a wait-set
        executor (rclpy's Python executors) yes; the C++ EventsExecutor dispatches every
        message event itself at little cost, and a message taken behind its back leaves it
        an event with nothing to take."""
        if self._batching is None:
            self._batching = isinstance(self.executor, Executor)
        return self._batching

    def _record(self, topic: str, subscription: Any, data: bytes, info: dict[str, Any]) -> None:
        single = subscription.get_publisher_count() == 1
        skipped = self._gaps.observe(topic, info.get("publication_sequence_number"), single)
        if skipped:
            self.get_logger().warning(
                f"{topic}: {skipped} message(s) lost before this one ({self._gaps.total()} on all topics so far): "
                "the recorder fell behind; raise qos_depth or give it more CPU",
                throttle_duration_sec=5.0,
            )
        stamp = self._log_time()
        if stamp is None:
            self._hold(topic, data)
            return
        self._drain(stamp)
        self._write(topic, data, stamp)

    def _hold(self, topic: str, data: bytes) -> None:
        if not self._pending.hold(topic, data):
            self.get_logger().warning(
                "no /clock yet and the pre-clock buffer is full: writing held messages with time 0",
                once=True,
            )
            self._drain(0)
            self._write(topic, data, 0)

    def _drain(self, stamp: int) -> None:
        for topic, data in self._pending.drain():
            self._write(topic, data, stamp)

    def _write(self, topic: str, data: bytes, stamp: int) -> None:
        back = self._clock_watch.advance(stamp)
        if back is not None:
            self.get_logger().warning(f"clock went back {back:.3f} s (restarted simulation?)",
                                      throttle_duration_sec=10.0)
        try:
            self._writer.write(topic, data, stamp)
        except OSError as exc:
            self._fail(f"cannot write to {self.output}: {exc}")

    def _flush(self) -> None:
        if self._closed:
            return
        if self._pending:
            stamp = self._log_time()
            if stamp is not None:
                self._drain(stamp)
        if self._writer.unflushed_messages:
            try:
                self._writer.flush()
            except OSError as exc:
                self._fail(f"cannot flush {self.output}: {exc}")

    def _fail(self, reason: str) -> None:
        if not self.failed:
            self.get_logger().fatal(f"{reason}; stopping the recording")
        self.failed = True

    # --- shutdown -------------------------------------------------------------
    def finish(self, executor: Executor) -> None:
        """Take what is already delivered to our readers before close() (it would be lost)."""
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        quiet_since, last_total = time.monotonic(), self.messages_written()
        while not self.failed and rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            total = self.messages_written()
            if total != last_total:
                quiet_since, last_total = time.monotonic(), total
            elif time.monotonic() - quiet_since > DRAIN_QUIET_S:
                break

    def messages_written(self) -> int:
        """Messages taken from the graph so far (written or waiting for the first /clock)."""
        return sum(self._writer.message_counts().values()) + len(self._pending)

    def close(self) -> None:
        """Write held messages, the summary and the footer; log the counts. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._pending:
                stamp = self._log_time()
                if stamp is None:
                    self.get_logger().warning(f"no /clock ever arrived: {len(self._pending)} messages stamped 0")
                self._drain(stamp or 0)
            lost = self._gaps.lost()
            self._writer.add_metadata(LOSSES_METADATA_NAME, {"total": self._gaps.total(), **lost})
            self._writer.close()
        except OSError as exc:
            self.get_logger().error(f"could not close {self.output} cleanly ({exc}); run mcap_recover on it")
            return
        report, error = close_report(self.output, self._writer.message_counts(), lost)
        self.get_logger().info(report)
        if error is not None:
            self.get_logger().error(error)


def main(args: list[str] | None = None) -> int:
    return run_node(McapRecorderNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
