"""coverage_node: per-image coverage and eta bookkeeping (paper section 3.1), shared by all UAVs.

Inputs: ``/terrain/elevation`` and ``/search/prior`` (latched RasterFields; the prior is NaN
outside the search domain), and per UAV ``/<uav>/camera/capture`` and ``/<uav>/odom``.
Outputs: ``/search/status`` (SearchStatus) right after every capture -- the simulator's
lockstep acknowledgement, ``uavs[i].images`` counts every processed capture and
``header.stamp`` is the capture's stamp --; ``/search/undetected`` (m) after every capture and
``/search/coverage`` (c) every ``publish_period`` sim seconds, both with ``revision`` = the
number of images processed; the status is also repeated every ``status_heartbeat_period``
wall seconds.

Captures that arrive before both terrain and prior are queued (never dropped) and processed
in arrival order once both are there. A capture with NaN in its pose or intrinsics, or an
unusable camera model, is logged, counted as rejected and adds no coverage; it still counts
as processed in ``images`` (so one bad message cannot stall the lockstep for the rest of the
run) and the node keeps running.
The capture's own FOV and image size are used; where they are unset (0) the preset named by
``camera_model`` is used instead. Camera orientation: ``camera_pose`` is the optical frame
(see ``coverage_tracker.sensing`` for the convention).

Restart policy
--------------
- With ``checkpoint_path`` set the state (c, counters, per-UAV figures, last capture sequence
  per UAV, validity) is written every ``checkpoint_period`` sim seconds (checked at each
  capture) and on shutdown (SIGINT/SIGTERM), atomically.
- On start, a checkpoint is resumed only if it exists, reads cleanly, carries the same
  ``run_id`` and was built on the same grid and prior. Otherwise the node starts from zero.
- Capture sequences are checked per UAV: the next one must be ``last + 1`` (``1`` for a UAV
  without history). A gap means images were taken that this bookkeeping never saw -- a start
  without a usable checkpoint after the mission began, captures taken between the last
  checkpoint and a crash, or lost messages. The node then sets ``SearchStatus.valid = false``
  for the rest of the run (persisted in checkpoints), logs an error naming the UAV and the
  number of lost images, and keeps counting the images it does see. It never silently
  restarts from zero. Older or repeated sequences are ignored as duplicates.
"""
from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sar_interfaces.msg import CameraCapture, RasterField, SearchStatus, UavSearchStatus

from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec, camera_spec
from sar_common.ros import qos
from sar_common.ros.conversions import anchor_from_msg, raster_from_msg, raster_to_msg, seconds_to_time, time_to_seconds
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass

from coverage_tracker.coverage import CheckpointError, CoverageState
from coverage_tracker.node_config import CoverageNodeConfig
from coverage_tracker.recall import RecallTable, RecallTableError, file_sha256
from coverage_tracker.sensing import camera_spec_from, gsd_cm, rotation_from_quaternion, sense

_ODOM_QUEUE_MAX = 100_000  # odometry kept while waiting for terrain/prior (oldest dropped first)


def _same_raster(grid: GridSpec, data: np.ndarray, held_grid: GridSpec, held: np.ndarray) -> bool:
    return grid == held_grid and np.array_equal(data, held, equal_nan=True)


class CoverageNode(Node):
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((CoverageNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__("coverage_node", **kwargs)
        c: CoverageNodeConfig = declare_dataclass(self, CoverageNodeConfig)
        self._uav_ids = list(c.uav_ids)
        recall_path, run_id, heartbeat = c.recall_table, c.run_id, c.status_heartbeat_period
        self._model = c.coverage_model
        self._publish_period = c.publish_period
        self._checkpoint_path = c.checkpoint_path
        self._checkpoint_period = c.checkpoint_period
        self._occlusion = c.occlusion
        self._ray_step = None if c.ray_step == 0.0 else float(c.ray_step)
        self._clearance = c.clearance
        try:
            self._recall = RecallTable.load(recall_path or None)
        except (RecallTableError, FileNotFoundError) as exc:
            raise ParameterError(f"parameter 'recall_table': {exc}") from None
        self._recall_sha256 = file_sha256(self._recall.source)
        self._run_id = run_id or time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())

        self._terrain: tuple[GridSpec, np.ndarray] | None = None
        self._prior: tuple[GridSpec, np.ndarray, GeoAnchor, int] | None = None
        self._state: CoverageState | None = None
        self._elevation: np.ndarray | None = None  # terrain on the coverage grid
        self._anchor = GeoAnchor(0.0, 0.0, 0.0)
        self._resumed = False
        self._captures: deque = deque()
        self._odometry: deque = deque(maxlen=_ODOM_QUEUE_MAX)
        self._last_stamp = Time()
        self._last_coverage_pub = -math.inf
        self._last_checkpoint = -math.inf
        self._process_times: list[float] = []
        self._warned: set[str] = set()

        self._status_pub = self.create_publisher(SearchStatus, names.SEARCH_STATUS, qos.RELIABLE)
        self._m_pub = self.create_publisher(RasterField, names.UNDETECTED_DENSITY, qos.LATEST)
        self._c_pub = self.create_publisher(RasterField, names.COVERAGE, qos.LATEST)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)
        self.create_subscription(RasterField, names.PRIOR_DENSITY, self._on_prior, qos.LATCHED)
        for uav_id in self._uav_ids:
            self.create_subscription(
                CameraCapture, names.uav_topic(uav_id, names.CAMERA_CAPTURE),
                lambda msg, u=uav_id: self._on_capture(u, msg), qos.CAPTURES,  # what a link cut held back too
            )
            self.create_subscription(
                Odometry, names.uav_topic(uav_id, names.ODOMETRY),
                lambda msg, u=uav_id: self._on_odometry(u, msg), qos.RELIABLE,
            )
        if heartbeat > 0:
            self.create_timer(heartbeat, self._heartbeat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"run '{self._run_id}', UAVs {self._uav_ids}, recall table {self._recall.source} "
            f"(sha256 {self._recall_sha256[:12]}, {self._recall.min_gsd_cm:g}-{self._recall.max_gsd_cm:g} cm/px), "
            f"coverage model {self._model}; "
            "waiting for terrain and prior"
        )

    # ------------------------------------------------------------------ static inputs
    def _on_terrain(self, msg: RasterField) -> None:
        try:
            grid, data = raster_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed terrain: {exc}")
            return
        if self._state is not None:
            if self._terrain is not None and not _same_raster(grid, data, *self._terrain[:2]):
                self.get_logger().error("terrain changed after the search started; keeping the first one")
            return
        self._terrain = (grid, data.astype(float))
        self._try_start()

    def _on_prior(self, msg: RasterField) -> None:
        try:
            grid, data = raster_from_msg(msg)
            anchor = anchor_from_msg(msg.anchor)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed prior: {exc}")
            return
        if self._state is not None:
            if self._prior is not None and not _same_raster(grid, data, *self._prior[:2]):
                self.get_logger().error("prior changed after the search started; keeping the first one")
            return
        self._prior = (grid, data.astype(float), anchor, int(msg.revision))
        self._try_start()

    def _try_start(self) -> None:
        if self._terrain is None or self._prior is None:
            return
        grid, prior, anchor, _ = self._prior
        try:
            fresh = CoverageState(grid, prior, run_id=self._run_id, model=self._model)
        except ValueError as exc:
            self.get_logger().error(f"unusable prior: {exc}; waiting for another one")
            self._prior = None
            return
        t_grid, t_data = self._terrain
        if t_grid == grid:
            elevation = t_data
        else:  # the coverage lives on the prior's grid: bring the DEM onto it
            x, y = grid.meshgrid()
            elevation = np.where(t_grid.contains(x, y), t_grid.sample_bilinear(t_data, x, y), np.nan)
            self.get_logger().info(f"terrain grid {t_grid} resampled onto the prior grid {grid}")
        if abs(fresh.prior_mass - 1.0) > 0.01:
            self.get_logger().warning(f"prior integrates to {fresh.prior_mass:.4f} over the domain; normalised to 1")
        self._elevation = elevation
        self._anchor = anchor
        self._state = self._resume_or(fresh)
        for uav_id in self._uav_ids:
            self._state.uav(uav_id)
        self.get_logger().info(
            f"search state ready: {grid.width} x {grid.height} cells of {grid.resolution} m, "
            f"{'resumed' if self._resumed else 'new'} run '{self._run_id}', eta {self._state.eta():.6f}, "
            f"{len(self._captures)} queued capture(s)"
        )
        self._publish_coverage(force=True)
        self._publish_undetected()
        self._publish_status()
        while self._odometry:
            self._process_odometry(*self._odometry.popleft())
        while self._captures:
            self._process_capture(*self._captures.popleft())

    def _resume_or(self, fresh: CoverageState) -> CoverageState:
        path = Path(self._checkpoint_path) if self._checkpoint_path else None
        if path is None or not path.exists():
            return fresh
        try:
            saved = CoverageState.load(path)
        except CheckpointError as exc:
            self.get_logger().error(f"{exc}; starting from zero")
            return fresh
        if saved.run_id != self._run_id:
            self.get_logger().warning(
                f"checkpoint {path} belongs to run '{saved.run_id}', not '{self._run_id}'; starting from zero "
                "(it will be overwritten)"
            )
            return fresh
        grid, prior, _, _ = self._prior
        if saved.model != self._model:
            self.get_logger().error(f"checkpoint {path} was made with coverage model {saved.model}, not {self._model}; "
                                    "starting from zero")
            return fresh
        if not saved.matches(grid, prior):
            self.get_logger().error(f"checkpoint {path} was made on another grid or prior; starting from zero")
            return fresh
        self._resumed = True
        counters = saved.counters
        self._last_checkpoint = counters.last_image_stamp if np.isfinite(counters.last_image_stamp) else -math.inf
        self.get_logger().info(
            f"resumed checkpoint {path}: {counters.images_total} images, eta {saved.eta():.6f}, valid {saved.valid}"
        )
        return saved

    # ------------------------------------------------------------------ dynamic inputs
    def _on_capture(self, uav_id: str, msg: CameraCapture) -> None:
        if self._state is None:
            self._captures.append((uav_id, msg))
            if "queue" not in self._warned:
                self._warned.add("queue")
                self.get_logger().warning("capture received before terrain and prior; queued")
            return
        self._process_capture(uav_id, msg)

    def _on_odometry(self, uav_id: str, msg: Odometry) -> None:
        if self._state is None:
            if len(self._odometry) == _ODOM_QUEUE_MAX and "odom_queue" not in self._warned:
                self._warned.add("odom_queue")
                self.get_logger().warning("odometry queue full while waiting for terrain and prior; dropping oldest")
            self._odometry.append((uav_id, msg))
            return
        self._process_odometry(uav_id, msg)

    def _process_odometry(self, uav_id: str, msg: Odometry) -> None:
        p = msg.pose.pose.position
        if not (math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z)):
            self._state.counters.rejected_odometry += 1
            self.get_logger().error(f"{uav_id}: odometry with non-finite position ({p.x}, {p.y}, {p.z}) skipped")
            return
        self._state.uav(uav_id).move_to(p.x, p.y)

    def _camera_of(self, msg: CameraCapture) -> CameraSpec:
        """The capture's own intrinsics, or the named preset where they are unset (0)."""
        values = (msg.horizontal_fov, msg.vertical_fov)
        if any(math.isnan(v) or math.isinf(v) for v in values):
            raise ValueError(f"non-finite field of view {values}")
        if msg.horizontal_fov > 0 and msg.vertical_fov > 0 and msg.image_width > 0 and msg.image_height > 0:
            return camera_spec_from(
                msg.horizontal_fov, msg.vertical_fov, msg.image_width, msg.image_height, msg.camera_model or "capture"
            )
        try:
            return camera_spec(msg.camera_model)
        except KeyError as exc:
            raise ValueError(f"capture has no intrinsics and {exc.args[0]}") from None

    def _process_capture(self, uav_id: str, msg: CameraCapture) -> None:
        t_start = time.perf_counter()
        state = self._state
        stamp = time_to_seconds(msg.header.stamp)
        figures = state.uav(uav_id)
        if msg.uav_id and msg.uav_id != uav_id and f"id_{uav_id}" not in self._warned:
            self._warned.add(f"id_{uav_id}")
            self.get_logger().warning(f"capture on {uav_id}'s topic says uav_id '{msg.uav_id}'; using {uav_id}")
        seq = int(msg.sequence)
        if seq == 0:
            state.count_rejected(uav_id)
            self.get_logger().error(f"{uav_id}: capture with sequence 0 skipped (sequences start at 1)")
            self._publish_status(msg.header.stamp)
            return
        if seq <= figures.last_sequence:
            state.counters.duplicates += 1
            self.get_logger().warning(
                f"{uav_id}: capture sequence {seq} already seen (last {figures.last_sequence}); ignored"
            )
            self._publish_status(msg.header.stamp)
            return
        expected = figures.last_sequence + 1
        if seq > expected:
            lost = seq - expected
            state.counters.missed += lost
            if figures.last_sequence == 0 and not self._resumed:
                reason = (f"{uav_id}: first capture seen has sequence {seq}: {lost} image(s) were taken before this "
                          "node started and no usable checkpoint holds them")
            else:
                reason = (f"{uav_id}: capture sequence jumped from {figures.last_sequence} to {seq}: "
                          f"{lost} image(s) lost")
            state.invalidate(reason)
            self.get_logger().error(reason + "; search status is marked invalid for the rest of this run")
        figures.last_sequence = seq
        try:
            self._account(uav_id, msg, stamp)
        except ValueError as exc:
            state.count_rejected(uav_id)
            self.get_logger().error(f"{uav_id}: capture {seq} skipped: {exc}")
            self._publish_status(msg.header.stamp)
            return
        self._last_stamp = msg.header.stamp
        self._publish_status(msg.header.stamp)
        self._publish_undetected(msg.header.stamp)
        self._publish_coverage(stamp=msg.header.stamp)
        self._maybe_checkpoint(stamp)
        self._process_times.append(time.perf_counter() - t_start)

    def _account(self, uav_id: str, msg: CameraCapture, stamp: float) -> None:
        if msg.header.frame_id not in ("", names.MAP_FRAME):
            raise ValueError(f"camera_pose frame '{msg.header.frame_id}' is not '{names.MAP_FRAME}'")
        pos = msg.camera_pose.position
        ori = msg.camera_pose.orientation
        position = np.array([pos.x, pos.y, pos.z], dtype=float)
        quaternion = np.array([ori.x, ori.y, ori.z, ori.w], dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise ValueError(f"non-finite camera pose {position.tolist()} {quaternion.tolist()}")
        if not math.isfinite(stamp):
            raise ValueError("non-finite stamp")
        spec = self._camera_of(msg)
        if rotation_from_quaternion(quaternion)[2, 2] > -0.1 and f"horizon_{uav_id}" not in self._warned:
            self._warned.add(f"horizon_{uav_id}")
            self.get_logger().warning(
                f"{uav_id}: the camera's optical axis points at or above the horizon; camera_pose must be the "
                "optical frame (z = viewing direction), see coverage_tracker.sensing"
            )
        grid = self._state.grid
        result = sense(
            grid, self._elevation, position, 0.0, spec, self._recall,
            orientation=quaternion, occlusion=self._occlusion, ray_step=self._ray_step, clearance=self._clearance,
        )
        self._state.add_image(uav_id, result.rows, result.cols, result.p, stamp=stamp)
        figures = self._state.uav(uav_id)
        ground = float(grid.sample_bilinear(self._elevation, position[0], position[1]))
        figures.height_above_terrain = float(position[2] - ground) if math.isfinite(ground) else math.nan
        hat = figures.height_above_terrain
        figures.gsd = float(gsd_cm(spec, hat)) if math.isfinite(hat) and hat > 0 else math.nan
        figures.footprint_area = result.footprint_area(grid)

    # ------------------------------------------------------------------ outputs
    def _publish_status(self, stamp: Time | None = None) -> None:
        state = self._state
        if state is None:
            return
        msg = SearchStatus()
        msg.header.frame_id = names.MAP_FRAME
        msg.header.stamp = stamp if stamp is not None else self._last_stamp
        msg.eta = state.eta()
        msg.elapsed = state.elapsed()
        msg.images_total = state.counters.images_total
        msg.run_id = self._run_id
        msg.valid = state.valid
        for uav_id in self._uav_ids:
            f = state.uav(uav_id)
            msg.uavs.append(
                UavSearchStatus(
                    uav_id=uav_id,
                    images=f.images,
                    eta_contribution=f.eta_contribution,
                    distance_flown=f.distance_flown,
                    height_above_terrain=f.height_above_terrain,
                    gsd=f.gsd,
                    footprint_area=f.footprint_area,
                    last_image_stamp=(
                        seconds_to_time(f.last_image_stamp) if math.isfinite(f.last_image_stamp) else Time()
                    ),
                )
            )
        self._status_pub.publish(msg)

    def _masked(self, values: np.ndarray) -> np.ndarray:
        return np.where(self._state.domain, values, np.nan)

    def _publish_undetected(self, stamp: Time | None = None) -> None:
        state = self._state
        self._m_pub.publish(
            raster_to_msg(
                state.grid, self._masked(state.undetected()), "undetected", "1/m^2", self._anchor,
                stamp=stamp if stamp is not None else self._last_stamp, revision=state.counters.images_total,
            )
        )

    def _publish_coverage(self, stamp: Time | None = None, force: bool = False) -> None:
        state = self._state
        t = time_to_seconds(stamp) if stamp is not None else -math.inf
        if not force and t - self._last_coverage_pub < self._publish_period:
            return
        self._last_coverage_pub = t if stamp is not None else self._last_coverage_pub
        self._c_pub.publish(
            raster_to_msg(
                state.grid, self._masked(state.c), "coverage", "1", self._anchor,
                stamp=stamp if stamp is not None else self._last_stamp, revision=state.counters.images_total,
            )
        )

    def _heartbeat(self) -> None:
        self._publish_status()

    # ------------------------------------------------------------------ checkpoints
    def _maybe_checkpoint(self, stamp: float) -> None:
        if self._checkpoint_path and stamp - self._last_checkpoint >= self._checkpoint_period:
            self.save_checkpoint()
            self._last_checkpoint = stamp

    def save_checkpoint(self) -> bool:
        if not self._checkpoint_path or self._state is None:
            return False
        try:
            self._state.save(self._checkpoint_path)
        except OSError as exc:
            self.get_logger().error(f"checkpoint {self._checkpoint_path} not written: {exc}")
            return False
        return True

    def close(self) -> None:
        """Final checkpoint and a summary line; call before destroying the node."""
        if self.save_checkpoint():
            self.get_logger().info(f"checkpoint written to {self._checkpoint_path}")
        if self._state is not None:
            times = np.array(self._process_times) * 1e3
            c = self._state.counters
            summary = (
                f"{c.images_total} images, eta {self._state.eta():.6f}, valid {self._state.valid}, "
                f"rejected {c.rejected} captures and {c.rejected_odometry} odometry messages, "
                f"duplicates {c.duplicates}, missed {c.missed}"
            )
            if times.size:
                summary += f", per-capture time median {np.median(times):.1f} ms, max {times.max():.1f} ms"
            self.get_logger().info(summary)


def main(args: list[str] | None = None) -> int:
    # run_node stops spinning on SIGINT/SIGTERM, then close() writes the final checkpoint
    # while the context (and logging to /rosout) is still valid.
    return run_node(CoverageNode, "coverage_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
