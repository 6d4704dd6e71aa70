"""``mcap_recorder``: records every topic of the run to one ROS 2 MCAP file.

Every ``discovery_period`` (wall time) the node lists the graph's topics and subscribes,
as raw CDR, to each new one that passes the include/exclude filters and has at least
one publisher, with a QoS matching the publishers' offers (:mod:`mission_recorder.selection`).
Receive stamps: :mod:`mission_recorder.stamps`; missed samples, counted and written as the
metadata record ``recording_losses`` on close: :mod:`mission_recorder.losses` (whoever stops
a recording must first let the writers' reliable repairs finish:
``Publisher.wait_for_all_acked``). Which topics are recorded or ignored, and what each
channel holds: :mod:`mission_recorder.catalog`. Every ``flush_period`` (wall time) the open
chunk is written and fsynced. SIGINT, SIGTERM and rclpy shutdown close the file cleanly;
after SIGKILL run ``mcap_recover`` on it. The MCAP logic is :mod:`mission_recorder.mcap_writer`.
"""
from __future__ import annotations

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
from sar_common.cdr import CdrDecodeError
from sar_common.names import CLOCK as CLOCK_TOPIC
from sar_common.ros.node_main import run_node, with_message_info
from sar_common.ros.params import ParameterError, declare_dataclass

from mission_recorder.catalog import CHECK, NEW, TopicCatalog, plan_channel, recording_text
from mission_recorder.losses import SequenceGapCounter, close_report
from mission_recorder.node_config import RecorderNodeConfig, open_writer, output_path, parse_selection, startup_text
from mission_recorder.schemas import SchemaNotFoundError, import_message_type
from mission_recorder.selection import RequestedQos, adapt_request, offered_qos_yaml
from mission_recorder.stamps import RECORDED_CLOCK, ClockWatch, PreClockBuffer, clock_stamp_ns

NODE_NAME = "mcap_recorder"
# On stop, keep taking delivered messages until the graph is quiet (bounded).
DRAIN_TIMEOUT_S = 5.0
DRAIN_QUIET_S = 0.3
# Messages taken from one topic per executor callback, beyond the first (others get their turn).
BATCH_LIMIT = 64
# Metadata record with the count of missed samples per topic (and in all, "total").
LOSSES_METADATA_NAME = "recording_losses"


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
        self._depth = c.qos_depth
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        # RECORDED_CLOCK: stamps from the /clock this node records (None until the first)
        self._recorded_clock = c.log_time_from == RECORDED_CLOCK
        self._recorded_now: int | None = None
        try:
            records, topic_filter = parse_selection(c)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.output = output_path(c.output, time.gmtime())
        self._writer = open_writer(self.output, c, records)
        self._topics = TopicCatalog(topic_filter)
        self._gaps = SequenceGapCounter()
        self._pending = PreClockBuffer(int(c.pre_clock_buffer_mb * 1e6))
        self._clock_watch = ClockWatch()
        self._closed = False
        self._batching: bool | None = None
        self.failed = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.context.on_shutdown(self.close)
        self.create_timer(c.discovery_period, self._discover, clock=self._wall)
        self.create_timer(c.flush_period, self._flush, clock=self._wall)
        self.get_logger().info(startup_text(self.output, c, self._use_sim_time))
        self._discover()

    # --- discovery ------------------------------------------------------------
    def _discover(self) -> None:
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            todo = self._topics.triage(topic)
            if todo == CHECK:
                self._check_new_publishers(topic)
            if todo != NEW:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # nothing to record yet; its offered QoS is unknown until a publisher appears
            self._start_recording(topic, types, infos)

    def unrecorded_topics(self) -> list[str]:
        """Published topics the filter selects that are not recorded yet (until the next discovery)."""
        return [topic for topic, _ in self.get_topic_names_and_types()
                if self._topics.is_candidate(topic) and self.get_publishers_info_by_topic(topic)]

    def _start_recording(self, topic: str, types: list[str], infos: list[Any]) -> None:
        plan = plan_channel(topic, types, infos)
        type_name = plan.type_name
        if plan.warning is not None:
            self.get_logger().warning(plan.warning)
        try:
            msg_class = import_message_type(type_name)
        except (ImportError, SchemaNotFoundError) as exc:
            self._ignore(topic, f"cannot load Python type {type_name}: {exc}")
            return
        request = adapt_request(topic, plan.offers, self._depth)
        try:
            self._writer.add_channel(topic, type_name, offered_qos_yaml(plan.offers), plan.type_hash)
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
        self._topics.record(topic, subscription, request)
        self.get_logger().info(recording_text(topic, type_name, request, len(plan.offers)))

    def _ignore(self, topic: str, reason: str) -> None:
        self.get_logger().error(self._topics.ignore(topic, reason))

    def _check_new_publishers(self, topic: str) -> None:
        publishers = ((bytes(i.endpoint_gid).hex(), f"{i.node_namespace.rstrip('/')}/{i.node_name}", i.qos_profile)
                      for i in self.get_publishers_info_by_topic(topic))
        for warning in self._topics.incompatible(topic, publishers):
            self.get_logger().warning(warning)

    # --- data -----------------------------------------------------------------
    def _log_time(self) -> int | None:
        """Receive stamp in ns, or None while simulated time has not started."""
        if self._recorded_clock:
            return self._recorded_now
        now = self.get_clock().now().nanoseconds
        if self._use_sim_time and now <= 0:
            return None
        return now

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if self._closed:
            return
        subscription = self._topics.recording[topic][0]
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
        if self._recorded_clock and topic == CLOCK_TOPIC:
            self._take_recorded_clock(data)
        stamp = self._log_time()
        if stamp is None:
            self._hold(topic, data)
            return
        self._drain(stamp)
        self._write(topic, data, stamp)

    def _take_recorded_clock(self, data: bytes) -> None:
        try:
            self._recorded_now = clock_stamp_ns(data)
        except CdrDecodeError as exc:  # recorded as it came; the time stays where it was
            self.get_logger().error(f"{CLOCK_TOPIC}: no time taken from a message: {exc}", throttle_duration_sec=5.0)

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
