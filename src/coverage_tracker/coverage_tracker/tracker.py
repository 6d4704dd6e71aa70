"""coverage_node's bookkeeping without ROS: the static inputs, the queues before the search
starts, the capture sequences, one image's accounting, the publication and checkpoint
schedules and the restart policy. The node (:mod:`coverage_tracker.coverage_node`) converts
messages to plain values, hands them to :class:`CoverageTracker` and publishes what it says.

Captures that arrive before both terrain and prior are queued (never dropped) and processed
in arrival order once both are there. A capture with NaN in its pose or intrinsics, or an
unusable camera model, is logged, counted as rejected and adds no coverage; it still counts
as processed in ``images`` (so one bad message cannot stall the lockstep for the rest of the
run). The capture's own FOV and image size are used; where they are unset (0) the preset
named by ``camera_model`` is used instead. ``camera_pose`` is the optical frame (see
:mod:`coverage_tracker.sensing` for the convention).

Restart policy
--------------
- With ``checkpoint_path`` set the state (c, counters, per-UAV figures, last capture sequence
  per UAV, validity) is written every ``checkpoint_period`` sim seconds (checked at each
  capture) and on shutdown (SIGINT/SIGTERM), atomically.
- On start, a checkpoint is resumed only if it exists, reads cleanly, carries the same
  ``run_id`` and coverage model and was built on the same grid and prior. Otherwise the
  node starts from zero.
- Capture sequences are checked per UAV: the next one must be ``last + 1`` (``1`` for a UAV
  without history). A gap means images were taken that this bookkeeping never saw -- a start
  without a usable checkpoint after the mission began, captures taken between the last
  checkpoint and a crash, or lost messages. The tracker then sets the status invalid for the
  rest of the run (persisted in checkpoints), logs an error naming the UAV and the number of
  lost images, and keeps counting the images it does see. It never silently restarts from
  zero. Older or repeated sequences are ignored as duplicates.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec, camera_spec

from coverage_tracker.coverage import CheckpointError, CoverageState
from coverage_tracker.node_config import CoverageNodeConfig
from coverage_tracker.recall import RecallTable
from coverage_tracker.sensing import camera_spec_from, gsd_cm, rotation_from_quaternion, sense

ODOM_QUEUE_MAX = 100_000  # odometry kept while waiting for terrain/prior (oldest dropped first)


@dataclass(frozen=True)
class CaptureIn:
    """A ``camera/capture`` (sar_interfaces/CameraCapture) as plain values."""

    uav_id: str                      # the UAV whose topic it came on
    claimed_id: str                  # the message's own uav_id ('' = unset)
    sequence: int
    stamp: float                     # [s]
    frame_id: str
    position: tuple[float, float, float]            # optical frame in map [m]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    horizontal_fov: float = 0.0      # [rad], 0: the preset's
    vertical_fov: float = 0.0
    image_width: int = 0             # [px], 0: the preset's
    image_height: int = 0
    camera_model: str = ""
    header_stamp: Any = None         # the node's own stamp object, handed back for publishing


def same_raster(grid: GridSpec, data: np.ndarray, held_grid: GridSpec, held: np.ndarray) -> bool:
    return grid == held_grid and np.array_equal(data, held, equal_nan=True)


def camera_of(c: CaptureIn) -> CameraSpec:
    """The capture's own intrinsics, or the named preset where they are unset (0)."""
    values = (c.horizontal_fov, c.vertical_fov)
    if any(math.isnan(v) or math.isinf(v) for v in values):
        raise ValueError(f"non-finite field of view {values}")
    if c.horizontal_fov > 0 and c.vertical_fov > 0 and c.image_width > 0 and c.image_height > 0:
        return camera_spec_from(c.horizontal_fov, c.vertical_fov, c.image_width, c.image_height,
                                c.camera_model or "capture")
    try:
        return camera_spec(c.camera_model)
    except KeyError as exc:
        raise ValueError(f"capture has no intrinsics and {exc.args[0]}") from None


def terrain_on_grid(t_grid: GridSpec, t_data: np.ndarray, grid: GridSpec) -> np.ndarray:
    """The DEM on ``grid`` (the prior's, where the coverage lives): as is on the same grid,
    else sampled bilinearly (NaN outside the DEM)."""
    if t_grid == grid:
        return t_data
    x, y = grid.meshgrid()
    return np.where(t_grid.contains(x, y), t_grid.sample_bilinear(t_data, x, y), np.nan)


class CoverageTracker:
    """The search state of coverage_node and everything that decides what it does with an
    input; ``log`` takes ``info``, ``warning`` and ``error`` lines (an rclpy logger)."""

    def __init__(self, config: CoverageNodeConfig, recall: RecallTable, run_id: str, log: Any) -> None:
        self.config, self.recall, self.run_id, self.log = config, recall, run_id, log
        self.uav_ids = list(config.uav_ids)
        self.ray_step = None if config.ray_step == 0.0 else float(config.ray_step)
        self.terrain: tuple[GridSpec, np.ndarray] | None = None
        self.prior: tuple[GridSpec, np.ndarray, GeoAnchor, int] | None = None
        self.state: CoverageState | None = None
        self.elevation: np.ndarray | None = None  # terrain on the coverage grid
        self.anchor = GeoAnchor(0.0, 0.0, 0.0)
        self.resumed = False
        self.captures: deque[CaptureIn] = deque()
        self.odometry: deque[tuple[str, float, float, float]] = deque(maxlen=ODOM_QUEUE_MAX)
        self.last_coverage_pub = -math.inf
        self.last_checkpoint = -math.inf
        self.process_times: list[float] = []  # [s] per accounted capture, publishing included
        self._warned: set[str] = set()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.log.warning(text)

    # ------------------------------------------------------------------ static inputs
    def offer_terrain(self, grid: GridSpec, data: np.ndarray) -> bool:
        """A terrain raster; whether the search started with it. After the start the first
        one is kept."""
        if self.state is not None:
            if self.terrain is not None and not same_raster(grid, data, *self.terrain[:2]):
                self.log.error("terrain changed after the search started; keeping the first one")
            return False
        self.terrain = (grid, data.astype(float))
        return self.try_start()

    def offer_prior(self, grid: GridSpec, data: np.ndarray, anchor: GeoAnchor, revision: int) -> bool:
        """A prior raster (NaN outside the domain); whether the search started with it."""
        if self.state is not None:
            if self.prior is not None and not same_raster(grid, data, *self.prior[:2]):
                self.log.error("prior changed after the search started; keeping the first one")
            return False
        self.prior = (grid, data.astype(float), anchor, int(revision))
        return self.try_start()

    def try_start(self) -> bool:
        """Build (or resume) the state once both rasters are there; whether it did. The
        queues are left for the caller to drain (:meth:`process_odometry`, :meth:`process_capture`)."""
        if self.terrain is None or self.prior is None:
            return False
        grid, prior, anchor, _ = self.prior
        try:
            fresh = CoverageState(grid, prior, run_id=self.run_id, model=self.config.coverage_model)
        except ValueError as exc:
            self.log.error(f"unusable prior: {exc}; waiting for another one")
            self.prior = None
            return False
        t_grid, t_data = self.terrain
        self.elevation = terrain_on_grid(t_grid, t_data, grid)
        if t_grid != grid:
            self.log.info(f"terrain grid {t_grid} resampled onto the prior grid {grid}")
        if abs(fresh.prior_mass - 1.0) > 0.01:
            self.log.warning(f"prior integrates to {fresh.prior_mass:.4f} over the domain; normalised to 1")
        self.anchor = anchor
        self.state = self.resume_or(fresh)
        for uav_id in self.uav_ids:
            self.state.uav(uav_id)
        self.log.info(
            f"search state ready: {grid.width} x {grid.height} cells of {grid.resolution} m, "
            f"{'resumed' if self.resumed else 'new'} run '{self.run_id}', eta {self.state.eta():.6f}, "
            f"{len(self.captures)} queued capture(s)")
        return True

    def resume_or(self, fresh: CoverageState) -> CoverageState:
        """The checkpoint's state where the restart policy allows it, else ``fresh``."""
        path = Path(self.config.checkpoint_path) if self.config.checkpoint_path else None
        if path is None or not path.exists():
            return fresh
        try:
            saved = CoverageState.load(path)
        except CheckpointError as exc:
            self.log.error(f"{exc}; starting from zero")
            return fresh
        if saved.run_id != self.run_id:
            self.log.warning(f"checkpoint {path} belongs to run '{saved.run_id}', not '{self.run_id}'; starting "
                             "from zero (it will be overwritten)")
            return fresh
        grid, prior, _, _ = self.prior
        model = self.config.coverage_model
        if saved.model != model:
            self.log.error(f"checkpoint {path} was made with coverage model {saved.model}, not {model}; "
                           "starting from zero")
            return fresh
        if not saved.matches(grid, prior):
            self.log.error(f"checkpoint {path} was made on another grid or prior; starting from zero")
            return fresh
        self.resumed = True
        counters = saved.counters
        self.last_checkpoint = counters.last_image_stamp if np.isfinite(counters.last_image_stamp) else -math.inf
        self.log.info(f"resumed checkpoint {path}: {counters.images_total} images, eta {saved.eta():.6f}, "
                      f"valid {saved.valid}")
        return saved

    # ------------------------------------------------------------------ dynamic inputs
    def queue_capture(self, c: CaptureIn) -> bool:
        """Before the start: keep ``c`` for later (True); after it: False (process it now)."""
        if self.state is not None:
            return False
        self.captures.append(c)
        self._warn_once("queue", "capture received before terrain and prior; queued")
        return True

    def queue_odometry(self, uav_id: str, x: float, y: float, z: float) -> bool:
        """Before the start: keep the position for later (True); after it: False."""
        if self.state is not None:
            return False
        if len(self.odometry) == ODOM_QUEUE_MAX:
            self._warn_once("odom_queue", "odometry queue full while waiting for terrain and prior; dropping oldest")
        self.odometry.append((uav_id, x, y, z))
        return True

    def process_odometry(self, uav_id: str, x: float, y: float, z: float) -> None:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.state.counters.rejected_odometry += 1
            self.log.error(f"{uav_id}: pose with non-finite position ({x}, {y}, {z}) skipped")
            return
        self.state.uav(uav_id).move_to(x, y)

    def process_capture(self, c: CaptureIn) -> bool:
        """Check ``c``'s sequence and account it; whether it added coverage (else it was a
        duplicate or rejected; the status is due either way)."""
        state, uav_id = self.state, c.uav_id
        figures = state.uav(uav_id)
        if c.claimed_id and c.claimed_id != uav_id:
            self._warn_once(f"id_{uav_id}", f"capture on {uav_id}'s topic says uav_id '{c.claimed_id}'; using {uav_id}")
        seq = int(c.sequence)
        if seq == 0:
            state.count_rejected(uav_id)
            self.log.error(f"{uav_id}: capture with sequence 0 skipped (sequences start at 1)")
            return False
        if seq <= figures.last_sequence:
            state.counters.duplicates += 1
            self.log.warning(f"{uav_id}: capture sequence {seq} already seen (last {figures.last_sequence}); ignored")
            return False
        expected = figures.last_sequence + 1
        if seq > expected:
            lost = seq - expected
            state.counters.missed += lost
            if figures.last_sequence == 0 and not self.resumed:
                reason = (f"{uav_id}: first capture seen has sequence {seq}: {lost} image(s) were taken before this "
                          "node started and no usable checkpoint holds them")
            else:
                reason = f"{uav_id}: capture sequence jumped from {figures.last_sequence} to {seq}: {lost} image(s) lost"
            state.invalidate(reason)
            self.log.error(reason + "; search status is marked invalid for the rest of this run")
        figures.last_sequence = seq
        try:
            self.account(c)
        except ValueError as exc:
            state.count_rejected(uav_id)
            self.log.error(f"{uav_id}: capture {seq} skipped: {exc}")
            return False
        return True

    def account(self, c: CaptureIn) -> None:
        """Add one image's detection probability (eq. 2) and the UAV's figures; ValueError
        (nothing added) for a capture that cannot be used."""
        if c.frame_id not in ("", names.MAP_FRAME):
            raise ValueError(f"camera_pose frame '{c.frame_id}' is not '{names.MAP_FRAME}'")
        position = np.array(c.position, dtype=float)
        quaternion = np.array(c.orientation, dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise ValueError(f"non-finite camera pose {position.tolist()} {quaternion.tolist()}")
        if not math.isfinite(c.stamp):
            raise ValueError("non-finite stamp")
        spec = camera_of(c)
        if rotation_from_quaternion(quaternion)[2, 2] > -0.1:
            self._warn_once(f"horizon_{c.uav_id}", f"{c.uav_id}: the camera's optical axis points at or above the "
                            "horizon; camera_pose must be the optical frame (z = viewing direction), see "
                            "coverage_tracker.sensing")
        grid, cfg = self.state.grid, self.config
        result = sense(grid, self.elevation, position, 0.0, spec, self.recall, orientation=quaternion,
                       occlusion=cfg.occlusion, ray_step=self.ray_step, clearance=cfg.clearance)
        self.state.add_image(c.uav_id, result.rows, result.cols, result.p, stamp=c.stamp)
        figures = self.state.uav(c.uav_id)
        ground = float(grid.sample_bilinear(self.elevation, position[0], position[1]))
        hat = figures.height_above_terrain = float(position[2] - ground) if math.isfinite(ground) else math.nan
        figures.gsd = float(gsd_cm(spec, hat)) if math.isfinite(hat) and hat > 0 else math.nan
        figures.footprint_area = result.footprint_area(grid)

    # ------------------------------------------------------------------ schedules
    def coverage_due(self, t: float | None, force: bool = False) -> bool:
        """Whether c is published for an image at sim time ``t`` (None: not an image's, then
        only ``force`` publishes and the period's start stays); ``publish_period`` apart."""
        if not force and (-math.inf if t is None else t) - self.last_coverage_pub < self.config.publish_period:
            return False
        if t is not None:
            self.last_coverage_pub = t
        return True

    def maybe_checkpoint(self, stamp: float) -> None:
        """At an image stamped ``stamp`` [s]: a checkpoint every ``checkpoint_period``."""
        if self.config.checkpoint_path and stamp - self.last_checkpoint >= self.config.checkpoint_period:
            self.save_checkpoint()
            self.last_checkpoint = stamp

    def save_checkpoint(self) -> bool:
        """Write the state to ``checkpoint_path`` (atomically); whether it was written."""
        path = self.config.checkpoint_path
        if not path or self.state is None:
            return False
        try:
            self.state.save(path)
        except OSError as exc:
            self.log.error(f"checkpoint {path} not written: {exc}")
            return False
        return True

    def summary(self) -> str | None:
        """The closing log line (None before the start)."""
        if self.state is None:
            return None
        times = np.array(self.process_times) * 1e3
        c = self.state.counters
        line = (f"{c.images_total} images, eta {self.state.eta():.6f}, valid {self.state.valid}, "
                f"rejected {c.rejected} captures and {c.rejected_odometry} poses, "
                f"duplicates {c.duplicates}, missed {c.missed}")
        if times.size:
            line += f", per-capture time median {np.median(times):.1f} ms, max {times.max():.1f} ms"
        return line
