"""coverage_node's bookkeeping without ROS (coverage_tracker.tracker): the queues before the
start, the capture sequences, the accounting against the pure sensing model, the schedules
and the restart policy, with real CoverageState, sensing and checkpoint files."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.presets import camera_spec

from coverage_tracker import sensing
from coverage_tracker.coverage import CoverageState
from coverage_tracker.node_config import CoverageNodeConfig
from coverage_tracker.recall import RecallTable
from coverage_tracker.tracker import ODOM_QUEUE_MAX, CaptureIn, CoverageTracker, camera_of, same_raster, \
    terrain_on_grid
from log_testlib import RecordingLog

TABLE = RecallTable.load()
GRID = GridSpec(-100.0, -100.0, 2.0, 100, 100)
ANCHOR = GeoAnchor(46.0, 7.0, 500.0)
CAMERA = camera_spec("zenmuse_x5s")


def rasters() -> tuple[np.ndarray, np.ndarray]:
    x, y = GRID.meshgrid()
    elevation = 10.0 * np.sin(x / 23.0) * np.cos(y / 31.0)
    prior = np.where(np.hypot(x, y) < 80.0, 1.0 + (x > 0), np.nan)
    return elevation, prior


def capture(seq: int, x: float = 0.0, y: float = 0.0, z: float = 60.0, t: float | None = None, uav: str = "uav0",
            **fields) -> CaptureIn:
    return CaptureIn(uav, fields.pop("claimed_id", uav), seq, float(seq) if t is None else t, fields.pop("frame_id", "map"),
                     (x, y, z), tuple(sensing.nadir_optical_quaternion(0.0)), CAMERA.horizontal_fov,
                     CAMERA.vertical_fov, CAMERA.image_width, CAMERA.image_height, CAMERA.name, **fields)


def started(log: RecordingLog | None = None, **config) -> CoverageTracker:
    tracker = CoverageTracker(CoverageNodeConfig(**{"uav_ids": ("uav0", "uav1"), **config}), TABLE, "run-a",
                              log or RecordingLog())
    elevation, prior = rasters()
    assert not tracker.offer_terrain(GRID, elevation)
    assert tracker.offer_prior(GRID, prior, ANCHOR, 3)
    return tracker


# --------------------------------------------------------------------------- helpers
def test_same_raster_and_terrain_on_grid():
    elevation, prior = rasters()
    assert same_raster(GRID, prior, GRID, prior.copy())  # NaN equal to NaN
    assert not same_raster(GRID, prior, replace(GRID, origin_x=0.0), prior)
    assert terrain_on_grid(GRID, elevation, GRID) is elevation
    fine = GridSpec(-50.0, -50.0, 1.0, 150, 100)  # half outside the DEM
    on_fine = terrain_on_grid(GRID, elevation, fine)
    x, y = fine.meshgrid()
    inside = GRID.contains(x, y)
    assert np.all(np.isnan(on_fine[~inside])) and np.all(np.isfinite(on_fine[inside]))
    assert on_fine[0, 0] == pytest.approx(GRID.sample_bilinear(elevation, x[0, 0], y[0, 0]))


def test_camera_of_uses_the_capture_then_the_preset():
    assert camera_of(capture(1)).image_width == CAMERA.image_width
    preset = camera_of(replace(capture(1), horizontal_fov=0.0, image_width=0))
    assert preset == CAMERA
    with pytest.raises(ValueError, match="non-finite field of view"):
        camera_of(replace(capture(1), vertical_fov=math.inf))
    with pytest.raises(ValueError, match="capture has no intrinsics"):
        camera_of(replace(capture(1), horizontal_fov=0.0, camera_model="no_such_camera"))


# --------------------------------------------------------------------------- start and queues
def test_inputs_before_the_start_are_queued_then_a_bad_prior_waits_for_another():
    log = RecordingLog()
    tracker = CoverageTracker(CoverageNodeConfig(), TABLE, "run-a", log)
    assert tracker.queue_capture(capture(1)) and tracker.queue_capture(capture(2))
    assert tracker.queue_odometry("uav0", 1.0, 2.0, 3.0)
    assert log.texts("warning") == ["capture received before terrain and prior; queued"]  # once
    elevation, prior = rasters()
    assert tracker.offer_terrain(GRID, elevation) is False  # no prior yet
    assert not tracker.offer_prior(GRID, np.full(GRID.shape, np.nan), ANCHOR, 0)
    assert tracker.prior is None and log.texts("error")[0].startswith("unusable prior")
    assert tracker.offer_prior(GRID, prior, ANCHOR, 1) is True
    assert "2 queued capture(s)" in log.texts("info")[-1] and "new run 'run-a'" in log.texts("info")[-1]
    assert not tracker.queue_capture(capture(3)) and not tracker.queue_odometry("uav0", 0.0, 0.0, 0.0)
    # a different raster after the start is refused, the same one silently
    assert not tracker.offer_prior(GRID, prior * 2, ANCHOR, 2)
    assert not tracker.offer_terrain(GRID, elevation)
    assert log.texts("error")[-1] == "prior changed after the search started; keeping the first one"


def test_odometry_queue_is_bounded_and_warns_once():
    log = RecordingLog()
    tracker = CoverageTracker(CoverageNodeConfig(), TABLE, "run-a", log)
    for k in range(ODOM_QUEUE_MAX + 2):
        tracker.queue_odometry("uav0", float(k), 0.0, 0.0)
    assert len(tracker.odometry) == ODOM_QUEUE_MAX and tracker.odometry[0][1] == 2.0
    assert log.texts("warning") == ["odometry queue full while waiting for terrain and prior; dropping oldest"]


def test_odometry_adds_distance_and_rejects_non_finite():
    log = RecordingLog()
    tracker = started(log)
    tracker.process_odometry("uav0", 0.0, 0.0, 50.0)
    tracker.process_odometry("uav0", 3.0, 4.0, 50.0)
    tracker.process_odometry("uav0", math.nan, 4.0, 50.0)
    assert tracker.state.uav("uav0").distance_flown == pytest.approx(5.0)
    assert tracker.state.counters.rejected_odometry == 1
    assert "uav0: pose with non-finite position (nan, 4.0, 50.0) skipped" in log.texts("error")


# --------------------------------------------------------------------------- captures
def test_an_accounted_capture_matches_the_sensing_model():
    tracker = started()
    c = capture(1, x=10.0, y=-5.0, z=70.0, t=2.5)
    assert tracker.process_capture(c)
    elevation, prior = rasters()
    expected = CoverageState(GRID, prior)
    result = sensing.sense(GRID, elevation, np.array(c.position), 0.0, CAMERA, TABLE,
                           orientation=np.array(c.orientation), occlusion=True, clearance=sensing.DEFAULT_CLEARANCE)
    expected.add_image("uav0", result.rows, result.cols, result.p, stamp=2.5)
    assert tracker.state.eta() == pytest.approx(expected.eta(), rel=1e-12) and tracker.state.eta() > 0.0
    figures = tracker.state.uav("uav0")
    ground = GRID.sample_bilinear(elevation, 10.0, -5.0)
    assert figures.images == 1 and figures.last_sequence == 1 and figures.last_image_stamp == 2.5
    assert figures.height_above_terrain == pytest.approx(70.0 - ground)
    assert figures.gsd == pytest.approx(sensing.gsd_cm(CAMERA, 70.0 - ground))
    assert figures.footprint_area == pytest.approx(result.footprint_area(GRID))


def test_sequences_zero_duplicate_and_gaps():
    log = RecordingLog()
    tracker = started(log)
    assert not tracker.process_capture(capture(0))
    assert log.texts("error")[-1] == "uav0: capture with sequence 0 skipped (sequences start at 1)"
    assert tracker.process_capture(capture(1))
    assert not tracker.process_capture(capture(1))
    assert log.texts("warning")[-1] == "uav0: capture sequence 1 already seen (last 1); ignored"
    assert tracker.state.valid
    assert tracker.process_capture(capture(4))  # 2 and 3 lost: still counted
    assert log.texts("error")[-1] == ("uav0: capture sequence jumped from 1 to 4: 2 image(s) lost; "
                                      "search status is marked invalid for the rest of this run")
    assert tracker.process_capture(capture(3, uav="uav1"))
    assert "uav1: first capture seen has sequence 3: 2 image(s) were taken before this" in log.texts("error")[-1]
    c = tracker.state.counters
    assert not tracker.state.valid and c.missed == 4 and c.duplicates == 1 and c.images_total == 4


def test_unusable_captures_are_rejected_but_processed():
    log = RecordingLog()
    tracker = started(log)
    assert not tracker.process_capture(capture(1, frame_id="odom"))
    assert log.texts("error")[-1] == "uav0: capture 1 skipped: camera_pose frame 'odom' is not 'map'"
    assert not tracker.process_capture(capture(2, z=math.nan))
    assert not tracker.process_capture(capture(3, t=math.nan))
    assert log.texts("error")[-1] == "uav0: capture 3 skipped: non-finite stamp"
    assert not tracker.process_capture(replace(capture(4), horizontal_fov=math.nan))
    c = tracker.state.counters
    assert c.rejected == 4 and c.images_total == 4 and tracker.state.uav("uav0").images == 4
    assert tracker.state.eta() == 0.0 and tracker.state.uav("uav0").last_sequence == 4


def test_warnings_once_for_a_foreign_id_and_a_camera_looking_up():
    log = RecordingLog()
    tracker = started(log)
    up = (0.0, 0.0, 0.0, 1.0)  # optical frame = map: its z (the viewing direction) points up
    for seq in (1, 2):
        assert tracker.process_capture(replace(capture(seq, claimed_id="uav7"), orientation=up))
    warnings = log.texts("warning")
    assert warnings.count("capture on uav0's topic says uav_id 'uav7'; using uav0") == 1
    assert sum("optical axis points at or above the horizon" in w for w in warnings) == 1


# --------------------------------------------------------------------------- schedules
def test_coverage_due_every_publish_period_or_when_forced():
    tracker = started(publish_period=5.0)
    assert tracker.coverage_due(None, force=True) and tracker.last_coverage_pub == -math.inf
    assert tracker.coverage_due(1.0) and not tracker.coverage_due(5.9) and tracker.coverage_due(6.0)
    assert tracker.last_coverage_pub == 6.0
    assert not tracker.coverage_due(None) and tracker.coverage_due(None, force=True)
    assert tracker.last_coverage_pub == 6.0  # a forced one without a stamp does not restart the period
    every = started(publish_period=0.0)
    assert every.coverage_due(1.0) and every.coverage_due(1.0)


def test_checkpoints_every_period_and_resumed_only_for_the_same_run(tmp_path):
    path = tmp_path / "state.npz"
    tracker = started(checkpoint_path=str(path), checkpoint_period=10.0)
    for seq in (1, 2, 3):
        tracker.process_capture(capture(seq, x=10.0 * seq, t=5.0 * seq))
        tracker.maybe_checkpoint(5.0 * seq)
    assert path.exists() and tracker.last_checkpoint == 15.0  # at 5 s (the first) and 15 s
    saved = CoverageState.load(path)
    assert saved.counters.images_total == 3 and saved.eta() == pytest.approx(tracker.state.eta())

    log = RecordingLog()
    resumed = started(log, checkpoint_path=str(path))
    assert resumed.resumed and resumed.state.counters.images_total == 3 and resumed.last_checkpoint == 15.0
    assert any(t.startswith(f"resumed checkpoint {path}: 3 images") for t in log.texts("info"))
    assert not resumed.process_capture(capture(3)) and resumed.process_capture(capture(4, t=20.0))
    assert resumed.state.valid

    other = CoverageTracker(CoverageNodeConfig(checkpoint_path=str(path)), TABLE, "run-b", RecordingLog())
    other.offer_terrain(GRID, rasters()[0])
    other.offer_prior(GRID, rasters()[1], ANCHOR, 0)
    assert not other.resumed and other.state.counters.images_total == 0
    assert any("belongs to run 'run-a', not 'run-b'" in t for t in other.log.texts("warning"))

    log = RecordingLog()
    model = started(log, checkpoint_path=str(path), coverage_model="paper_eq2")
    assert not model.resumed and "made with coverage model independent_looks" in log.texts("error")[0]
    path.write_bytes(b"not a checkpoint")
    log = RecordingLog()
    assert not started(log, checkpoint_path=str(path)).resumed and log.texts("error")[0].endswith("starting from zero")


def test_checkpoint_write_failure_is_logged_and_summary():
    log = RecordingLog()
    tracker = started(log, checkpoint_path="/proc/no/such/dir/state.npz")
    assert not tracker.save_checkpoint()
    assert log.texts("error")[-1].startswith("checkpoint /proc/no/such/dir/state.npz not written")
    tracker.process_capture(capture(1))
    tracker.process_times += [0.002, 0.004]
    assert tracker.summary() == (f"1 images, eta {tracker.state.eta():.6f}, valid True, rejected 0 captures and 0 "
                                 "poses, duplicates 0, missed 0, per-capture time median 3.0 ms, "
                                 "max 4.0 ms")
    assert CoverageTracker(CoverageNodeConfig(), TABLE, "r", RecordingLog()).summary() is None
    assert not CoverageTracker(CoverageNodeConfig(), TABLE, "r", RecordingLog()).save_checkpoint()
