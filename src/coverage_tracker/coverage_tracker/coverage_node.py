"""coverage_node: per-image coverage and eta bookkeeping (paper section 3.1), shared by all UAVs.

Inputs: ``/terrain/elevation`` and ``/search/prior`` (latched RasterFields; the prior is NaN
outside the search domain), and per UAV ``/<uav>/camera/capture`` and ``/<uav>/pose``.
Outputs: ``/search/status`` (SearchStatus) right after every capture -- the simulator's
lockstep acknowledgement, ``uavs[i].images`` counts every processed capture and
``header.stamp`` is the capture's stamp --; ``/search/undetected`` (m) after every capture and
``/search/coverage`` (c) every ``publish_period`` sim seconds, both with ``revision`` = the
number of images processed; the status is also repeated every ``status_heartbeat_period``
wall seconds. ``SearchStatus.valid`` is false for the rest of the run once images are known
to be lost.

The queues, the capture sequences, the accounting, the checkpoints and the restart policy
are :class:`coverage_tracker.tracker.CoverageTracker` (no rclpy); this node converts the
messages for it and publishes what it decides.
"""
from __future__ import annotations

import math
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sar_interfaces.msg import CameraCapture, RasterField, SearchStatus, UavSearchStatus

from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common import cdr
from sar_common.ros import qos
from sar_common.ros.conversions import raster_to_msg, seconds_to_time, take_message, take_raster, take_terrain, \
    time_to_seconds
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass

from coverage_tracker.node_config import CoverageNodeConfig
from coverage_tracker.recall import RecallTable, RecallTableError, file_sha256
from coverage_tracker.tracker import CaptureIn, CoverageTracker


def capture_in(uav_id: str, msg: CameraCapture) -> CaptureIn:
    """The tracker's plain view of a capture that came on ``uav_id``'s topic."""
    p, o = msg.camera_pose.position, msg.camera_pose.orientation
    return CaptureIn(uav_id, msg.uav_id, int(msg.sequence), time_to_seconds(msg.header.stamp), msg.header.frame_id,
                     (p.x, p.y, p.z), (o.x, o.y, o.z, o.w), msg.horizontal_fov, msg.vertical_fov,
                     msg.image_width, msg.image_height, msg.camera_model, header_stamp=msg.header.stamp)


class CoverageNode(Node):
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((CoverageNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__("coverage_node", **kwargs)
        c: CoverageNodeConfig = declare_dataclass(self, CoverageNodeConfig)
        try:
            recall = RecallTable.load(c.recall_table or None)
        except (RecallTableError, FileNotFoundError) as exc:
            raise ParameterError(f"parameter 'recall_table': {exc}") from None
        recall_sha256 = file_sha256(recall.source)
        run_id = c.run_id or time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())
        self._tracker = CoverageTracker(c, recall, run_id, self.get_logger())
        self._last_stamp = Time()

        self._status_pub = self.create_publisher(SearchStatus, names.SEARCH_STATUS, qos.RELIABLE)
        self._m_pub = self.create_publisher(RasterField, names.UNDETECTED_DENSITY, qos.LATEST)
        self._c_pub = self.create_publisher(RasterField, names.COVERAGE, qos.LATEST)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)
        self.create_subscription(RasterField, names.PRIOR_DENSITY, self._on_prior, qos.LATCHED)
        for uav_id in c.uav_ids:
            self.create_subscription(
                CameraCapture, names.uav_topic(uav_id, names.CAMERA_CAPTURE),
                lambda msg, u=uav_id: self._on_capture(u, msg), qos.CAPTURES,  # what a link cut held back too
            )
            # the pose (at the simulator's pose_period), not the odometry of every step: the
            # distance flown needs no more (a sum of the legs between poses)
            self.create_subscription(  # raw: decoded by sar_common.cdr
                PoseStamped, names.uav_topic(uav_id, names.POSE),
                lambda data, u=uav_id: self._on_pose(u, data), qos.RELIABLE, raw=True,
            )
        if c.status_heartbeat_period > 0:
            self.create_timer(c.status_heartbeat_period, self._heartbeat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"run '{run_id}', UAVs {list(c.uav_ids)}, recall table {recall.source} "
            f"(sha256 {recall_sha256[:12]}, {recall.min_gsd_cm:g}-{recall.max_gsd_cm:g} cm/px), "
            f"coverage model {c.coverage_model}; "
            "waiting for terrain and prior"
        )

    # ------------------------------------------------------------------ static inputs
    def _on_terrain(self, msg: RasterField) -> None:
        take_terrain(msg, self._offer_terrain, self.get_logger())

    def _offer_terrain(self, grid: GridSpec, data: np.ndarray) -> None:
        if self._tracker.offer_terrain(grid, data):
            self._on_started()

    def _on_prior(self, msg: RasterField) -> None:
        def offer(grid: GridSpec, data: np.ndarray, anchor: GeoAnchor) -> None:
            if self._tracker.offer_prior(grid, data, anchor, int(msg.revision)):
                self._on_started()

        take_raster(msg, offer, self.get_logger(), "prior")

    def _on_started(self) -> None:
        """The first outputs, then the inputs queued before the start, in arrival order."""
        tracker = self._tracker
        self._publish_coverage(force=True)
        self._publish_undetected()
        self._publish_status()
        while tracker.odometry:
            tracker.process_odometry(*tracker.odometry.popleft())
        while tracker.captures:
            self._process_capture(tracker.captures.popleft())

    # ------------------------------------------------------------------ dynamic inputs
    def _on_capture(self, uav_id: str, msg: CameraCapture) -> None:
        capture = capture_in(uav_id, msg)
        if not self._tracker.queue_capture(capture):
            self._process_capture(capture)

    def _on_pose(self, uav_id: str, data: bytes) -> None:
        msg = take_message(data, cdr.POSE_STAMPED, self.get_logger(), f"{uav_id}: ignoring pose")
        if msg is None:
            return
        p = msg.pose.position
        if not self._tracker.queue_odometry(uav_id, p.x, p.y, p.z):
            self._tracker.process_odometry(uav_id, p.x, p.y, p.z)

    def _process_capture(self, capture: CaptureIn) -> None:
        t_start = time.perf_counter()
        stamp = capture.header_stamp
        if not self._tracker.process_capture(capture):
            self._publish_status(stamp)
            return
        self._last_stamp = stamp
        self._publish_status(stamp)
        self._publish_undetected(stamp)
        self._publish_coverage(stamp=stamp)
        self._tracker.maybe_checkpoint(capture.stamp)
        self._tracker.process_times.append(time.perf_counter() - t_start)

    # ------------------------------------------------------------------ outputs
    def _publish_status(self, stamp: Time | None = None) -> None:
        tracker = self._tracker
        state = tracker.state
        if state is None:
            return
        msg = SearchStatus()
        msg.header.frame_id = names.MAP_FRAME
        msg.header.stamp = stamp if stamp is not None else self._last_stamp
        msg.eta = state.eta()
        msg.elapsed = state.elapsed()
        msg.images_total = state.counters.images_total
        msg.run_id = tracker.run_id
        msg.valid = state.valid
        for uav_id in tracker.uav_ids:
            f = state.uav(uav_id)
            msg.uavs.append(UavSearchStatus(
                uav_id=uav_id, images=f.images, eta_contribution=f.eta_contribution,
                distance_flown=f.distance_flown, height_above_terrain=f.height_above_terrain, gsd=f.gsd,
                footprint_area=f.footprint_area,
                last_image_stamp=seconds_to_time(f.last_image_stamp) if math.isfinite(f.last_image_stamp) else Time(),
            ))
        self._status_pub.publish(msg)

    def _raster(self, values: np.ndarray, field_name: str, units: str, stamp: Time | None) -> RasterField:
        """``values`` on the coverage grid, NaN outside the domain, revision = images processed."""
        state = self._tracker.state
        return raster_to_msg(state.grid, np.where(state.domain, values, np.nan), field_name, units,
                             self._tracker.anchor, stamp=stamp if stamp is not None else self._last_stamp,
                             revision=state.counters.images_total)

    def _publish_undetected(self, stamp: Time | None = None) -> None:
        self._m_pub.publish(self._raster(self._tracker.state.undetected(), "undetected", "1/m^2", stamp))

    def _publish_coverage(self, stamp: Time | None = None, force: bool = False) -> None:
        if self._tracker.coverage_due(time_to_seconds(stamp) if stamp is not None else None, force):
            self._c_pub.publish(self._raster(self._tracker.state.c, "coverage", "1", stamp))

    def _heartbeat(self) -> None:
        self._publish_status()

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> bool:
        return self._tracker.save_checkpoint()

    def close(self) -> None:
        """Final checkpoint and a summary line; call before destroying the node."""
        if self.save_checkpoint():
            self.get_logger().info(f"checkpoint written to {self._tracker.config.checkpoint_path}")
        summary = self._tracker.summary()
        if summary is not None:
            self.get_logger().info(summary)


def main(args: list[str] | None = None) -> int:
    # run_node stops spinning on SIGINT/SIGTERM, then close() writes the final checkpoint
    # while the context (and logging to /rosout) is still valid.
    return run_node(CoverageNode, "coverage_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
