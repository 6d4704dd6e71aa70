"""coverage_node as a separate process over DDS: eta vs. the pure computation, queueing, bad
captures, and the restart policy (no checkpoint -> valid = false; checkpoint -> resumed)."""
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sar_interfaces.msg import CameraCapture, RasterField, SearchStatus

from ros_testlib import RosSession
from wait_testlib import scaled
from sar_common import names
from sar_common.geodesy import PAPER_HOME
from sar_common.grid import GridSpec
from sar_common.presets import camera_spec
from sar_common.ros import qos
from sar_common.ros.conversions import raster_from_msg, raster_to_msg, seconds_to_time

from coverage_tracker import sensing
from coverage_tracker.coverage import CoverageState
from coverage_tracker.recall import RecallTable

pytestmark = pytest.mark.slow

PARAMS = Path(__file__).resolve().parents[2] / "src" / "coverage_tracker" / "config" / "coverage_node.yaml"
TABLE = RecallTable.load()  # the node's default table


def _scenario():
    grid = GridSpec(-150.0, -120.0, 2.0, 150, 120)
    x, y = grid.meshgrid()
    # Hills plus a sharp ridge so that occlusion matters.
    elev = 20 * np.sin(x / 29.0) * np.cos(y / 17.0) + np.where(np.abs(x - 10) < 3, 35.0, 0.0)
    prior = np.zeros(grid.shape)
    prior[(np.abs(x + 30) < 60) & (np.abs(y) < 50)] = 1.0
    prior[np.hypot(x - 50, y - 10) < 30] = 3.0
    prior[(np.abs(x) > 140) | (np.abs(y) > 110)] = np.nan
    # What the node receives: float32 rasters.
    return grid, elev.astype(np.float32).astype(float), prior.astype(np.float32).astype(float)


def _capture(uav, seq, xyz, yaw, t, camera="zenmuse_x5s", intrinsics=True):
    msg = CameraCapture()
    msg.header.stamp = seconds_to_time(t)
    msg.header.frame_id = names.MAP_FRAME
    msg.uav_id = uav
    msg.sequence = seq
    msg.camera_pose.position.x, msg.camera_pose.position.y, msg.camera_pose.position.z = (float(v) for v in xyz)
    q = sensing.nadir_optical_quaternion(yaw)
    o = msg.camera_pose.orientation
    o.x, o.y, o.z, o.w = q
    msg.camera_model = camera
    if intrinsics:
        spec = camera_spec(camera)
        msg.horizontal_fov, msg.vertical_fov = spec.horizontal_fov, spec.vertical_fov
        msg.image_width, msg.image_height = spec.image_width, spec.image_height
    return msg


def _expected(grid, elev, prior, captures):
    """The same captures through the pure modules."""
    state = CoverageState(grid, prior)
    for msg in captures:
        p = msg.camera_pose
        r, c, pw = sensing.detection_probability(
            grid, elev, (p.position.x, p.position.y, p.position.z), 0.0, camera_spec(msg.camera_model), TABLE,
            orientation=(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w),
        )
        state.add_image(msg.uav_id, r, c, pw)
    return state


class Harness(RosSession):
    """Test-side DDS participant in its own ROS domain, and the node process (restarted at will)."""

    def __init__(self, domain: int, uavs: list[str], tmp_path: Path):
        super().__init__(domain, "coverage_test_driver")
        self.domain, self.uavs, self.tmp = domain, uavs, tmp_path
        self.status: list[SearchStatus] = []
        self.undetected: list[RasterField] = []
        self._status_reader = None
        self.renew_status_reader()
        self.node.create_subscription(RasterField, names.UNDETECTED_DENSITY, self.undetected.append, qos.LATEST)
        self.terrain_pub = self.node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
        self.prior_pub = self.node.create_publisher(RasterField, names.PRIOR_DENSITY, qos.LATCHED)
        self.capture_pubs: dict = {}
        self.renew_capture_publishers()
        self.pose_pubs = {
            u: self.node.create_publisher(PoseStamped, names.uav_topic(u, names.POSE), qos.RELIABLE) for u in uavs
        }
        self.proc: subprocess.Popen | None = None
        self.node_logs: list[Path] = []

    def renew_status_reader(self) -> None:
        """A new /search/status reader and an empty ``status``: statuses of a stopped node still
        in the old reader's queue (not yet taken) go with it, instead of being taken after a
        restart as if the new node had sent them."""
        if self._status_reader is not None:
            self.node.destroy_subscription(self._status_reader)
        self.status.clear()
        self._status_reader = self.node.create_subscription(
            SearchStatus, names.SEARCH_STATUS, self.status.append, qos.RELIABLE)

    def renew_capture_publishers(self) -> None:
        """New capture writers, with empty histories: captures are transient local (qos.CAPTURES),
        so a restarted node gets every capture the old writers hold; new ones hold none, as
        when the images are gone for good."""
        for pub in self.capture_pubs.values():
            self.node.destroy_publisher(pub)
        self.capture_pubs = {
            u: self.node.create_publisher(CameraCapture, names.uav_topic(u, names.CAMERA_CAPTURE), qos.CAPTURES)
            for u in self.uavs
        }

    def start_node(self, wait_status: bool = False, **params):
        args = [sys.executable, "-m", "coverage_tracker.coverage_node", "--ros-args", "--params-file", str(PARAMS),
                "-p", "use_sim_time:=false", "-p", f"uav_ids:=[{','.join(self.uavs)}]"]
        for key, value in params.items():
            args += ["-p", f"{key}:={value}"]
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain))
        log = self.tmp / f"node_{len(self.node_logs)}.log"
        self.node_logs.append(log)
        self.proc = subprocess.Popen(args, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
        pubs = list(self.capture_pubs.values()) + list(self.pose_pubs.values())
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), 20.0, "node's subscriptions")
        if wait_status:  # after a SIGKILL the dead node's endpoints linger: wait for the new node itself
            n = len(self.status)
            self.spin_until(lambda: len(self.status) > n, 20.0, "the new node's first status")
            self.spin_for(0.3)

    def stop_node(self, sig=signal.SIGINT):
        if self.proc is None:
            return
        before = {t: p.get_subscription_count() for t, p in self.capture_pubs.items()}
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            if sig != signal.SIGKILL:
                assert self.proc.returncode == 0, f"node exited with {self.proc.returncode}\n{self.log_text()}"
        self.proc = None
        self.renew_status_reader()
        if sig == signal.SIGKILL:
            return  # no clean DDS exit: its endpoints linger until their lease expires
        # Wait until the test side has seen the node leave (a SIGKILLed one may still linger).
        self.spin_until(lambda: all(p.get_subscription_count() < before[t] for t, p in self.capture_pubs.items()),
                        10.0, "node to leave the graph")

    def log_text(self) -> str:
        """Every node process's log (what a failed wait shows)."""
        return "\n".join(p.read_text() for p in self.node_logs if p.exists())

    logs = log_text

    def publish_scene(self, grid, elev, prior):
        self.terrain_pub.publish(raster_to_msg(grid, elev, "elevation", "m", PAPER_HOME, revision=1))
        self.prior_pub.publish(raster_to_msg(grid, prior, "prior", "1/m^2", PAPER_HOME, revision=1))

    def publish_until_status(self, uav: str, msg, images_total: int, timeout=20.0) -> SearchStatus:
        """Publish a capture until its status arrives: a just-restarted node's reader may not
        be matched yet when the first copy goes out, and the node ignores repeated sequences."""
        deadline = time.monotonic() + scaled(timeout)
        while time.monotonic() < deadline:
            self.capture_pubs[uav].publish(msg)
            self.spin_for(1.0)
            if any(s.images_total == images_total for s in self.status):
                break
        return self.status_with(images_total, timeout=1.0)

    def status_with(self, images_total: int, timeout=15.0) -> SearchStatus:
        self.spin_until(lambda: any(s.images_total == images_total for s in self.status), timeout,
                        f"status with images_total == {images_total}")
        return [s for s in self.status if s.images_total == images_total][-1]

    def close(self):
        try:
            if self.proc is not None and self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        finally:
            super().close()


@pytest.fixture
def harness_factory(tmp_path, ros_domain):
    made = []

    def make(uavs):
        h = Harness(ros_domain, uavs, tmp_path)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def test_coverage_node_eta_matches_pure_computation(harness_factory):
    grid, elev, prior = _scenario()
    h = harness_factory(["uav0", "uav1"])
    h.start_node(run_id="eta_test")
    z = lambda x, y: float(grid.sample_bilinear(elev, x, y))  # noqa: E731
    caps = [
        _capture("uav0", 1, (-60, -10, z(-60, -10) + 55), 0.0, 10.0),
        _capture("uav1", 1, (20, 5, z(20, 5) + 45), 1.2, 10.0, camera="zenmuse_z30", intrinsics=False),
        _capture("uav0", 2, (-40, -10, z(-40, -10) + 55), 0.0, 12.0),
        _capture("uav1", 2, (5, 20, z(5, 20) + 60), 2.0, 12.0, camera="mavic_2_enterprise_dual"),
        _capture("uav0", 4, (-20, -5, z(-20, -5) + 55), 0.3, 16.0),
    ]
    bad = _capture("uav0", 3, (math.nan, 0, 50), 0.0, 14.0)
    # The first capture arrives before terrain and prior: it must be queued, not dropped.
    h.capture_pubs["uav0"].publish(caps[0])
    h.spin_for(1.0)
    assert h.status == []  # no state yet, no status
    h.publish_scene(grid, elev, prior)
    first = h.status_with(1)
    assert first.valid and first.uavs[0].images == 1
    for msg in caps[1:3]:
        h.capture_pubs[msg.uav_id].publish(msg)
    h.capture_pubs["uav0"].publish(bad)
    for msg in caps[3:]:
        h.capture_pubs[msg.uav_id].publish(msg)
    status = h.status_with(6)  # 5 accounted + 1 rejected (NaN pose): every processed capture is acknowledged
    assert h.proc.poll() is None, "node died on a NaN capture"
    expected = _expected(grid, elev, prior, caps)
    assert status.valid, h.log_text()
    assert status.run_id == "eta_test"
    assert status.eta == pytest.approx(expected.eta(), abs=1e-9)
    assert status.eta > 0.05
    assert [u.uav_id for u in status.uavs] == ["uav0", "uav1"]
    assert [u.images for u in status.uavs] == [4, 2]
    for u in status.uavs:
        assert u.eta_contribution == pytest.approx(expected.uavs[u.uav_id].eta_contribution, abs=1e-9)
    assert sum(u.eta_contribution for u in status.uavs) == pytest.approx(status.eta, abs=1e-12)
    assert status.header.stamp.sec == 16
    assert status.elapsed == pytest.approx(6.0)
    assert status.uavs[0].height_above_terrain == pytest.approx(55.0, abs=1e-6)
    assert status.uavs[0].gsd == pytest.approx(sensing.gsd_cm(camera_spec("zenmuse_x5s"), 55.0), rel=1e-9)
    assert status.uavs[0].footprint_area > 1000
    assert "capture 3 skipped" in h.log_text()
    # Distance flown from the poses (horizontal), a NaN message skipped; the heartbeat re-sends the status.
    for x, y in [(0.0, 0.0), (3.0, 4.0), (math.nan, 1.0), (3.0, 10.0)]:
        pose = PoseStamped()
        pose.header.frame_id = names.MAP_FRAME
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, 50.0 + x
        h.pose_pubs["uav0"].publish(pose)
    h.spin_until(lambda: h.status and abs(h.status[-1].uavs[0].distance_flown - 11.0) < 1e-9, 5.0, "distance 11 m")
    assert h.status[-1].uavs[1].distance_flown == 0.0
    assert "pose with non-finite position" in h.log_text()
    # m after the last capture, as published for the planner.
    h.spin_until(lambda: any(m.revision == 6 for m in h.undetected), 5.0, "undetected field revision 6")
    m_grid, m = raster_from_msg([m for m in h.undetected if m.revision == 6][-1])
    assert m_grid == grid
    dom = np.isfinite(prior)
    assert np.all(np.isnan(m[~dom]))
    np.testing.assert_allclose(m[dom], expected.undetected()[dom], rtol=1e-6)
    h.stop_node()


def test_coverage_node_restart_without_checkpoint_is_invalid(harness_factory):
    grid, elev, prior = _scenario()
    h = harness_factory(["uav0"])
    h.publish_scene(grid, elev, prior)
    h.start_node(run_id="r1")
    h.capture_pubs["uav0"].publish(_capture("uav0", 1, (-60, 0, 70), 0.0, 2.0))
    h.capture_pubs["uav0"].publish(_capture("uav0", 2, (-40, 0, 70), 0.0, 4.0))
    assert h.status_with(2).valid
    h.stop_node()
    h.renew_capture_publishers()
    h.start_node(run_id="r1")  # no checkpoint configured: the two images are gone
    h.capture_pubs["uav0"].publish(_capture("uav0", 3, (-20, 0, 70), 0.0, 6.0))
    status = h.status_with(1)
    assert not status.valid
    assert status.uavs[0].images == 1
    assert "first capture seen has sequence 3" in h.log_text()
    # It stays invalid for the rest of the run.
    h.capture_pubs["uav0"].publish(_capture("uav0", 4, (0, 0, 70), 0.0, 8.0))
    assert not h.status_with(2).valid
    h.stop_node()


def test_coverage_node_restart_with_checkpoint_resumes(harness_factory, tmp_path):
    grid, elev, prior = _scenario()
    ckpt = tmp_path / "coverage.npz"
    h = harness_factory(["uav0"])
    h.publish_scene(grid, elev, prior)
    caps = [_capture("uav0", k + 1, (-60 + 20 * k, 5 * k, 70), 0.2 * k, 2.0 * (k + 1)) for k in range(4)]
    # A long checkpoint period: only the first image and the shutdown write the file, so the
    # resumed state proves that the shutdown checkpoint holds both images.
    h.start_node(run_id="r2", checkpoint_path=str(ckpt), checkpoint_period=1000.0)
    for msg in caps[:2]:
        h.capture_pubs["uav0"].publish(msg)
    assert h.status_with(2).valid
    h.stop_node(signal.SIGTERM)
    assert ckpt.exists()
    assert CoverageState.load(ckpt).counters.images_total == 2
    h.start_node(run_id="r2", checkpoint_path=str(ckpt), checkpoint_period=1000.0)
    status = h.publish_until_status("uav0", caps[2], 3)
    assert status.valid, h.log_text()
    assert status.uavs[0].images == 3
    assert status.eta == pytest.approx(_expected(grid, elev, prior, caps[:3]).eta(), abs=1e-9)
    assert status.elapsed == pytest.approx(4.0)
    # A crash (SIGKILL: no shutdown checkpoint) loses image 3, which came after the last
    # checkpoint; the resumed node sees sequence 4 after 2 and must report valid = false.
    h.stop_node(signal.SIGKILL)
    assert CoverageState.load(ckpt).counters.images_total == 2
    h.renew_capture_publishers()  # image 3 is gone from the writers too
    h.start_node(wait_status=True, run_id="r2", checkpoint_path=str(ckpt), checkpoint_period=1000.0)
    assert h.status[-1].images_total == 2 and h.status[-1].valid  # resumed, not yet aware of the loss
    status = h.publish_until_status("uav0", caps[3], 3)
    assert not status.valid
    assert "jumped from 2 to 4" in h.log_text()
    h.stop_node()
    # A different run id must not pick up this mission's checkpoint.
    h.renew_capture_publishers()  # a new run: new vehicles' writers
    h.start_node(wait_status=True, run_id="r3", checkpoint_path=str(ckpt), checkpoint_period=1000.0)
    status = h.publish_until_status("uav0", _capture("uav0", 1, (-60, 0, 70), 0.0, 2.0), 1)
    assert status.valid and status.run_id == "r3"
    assert status.eta == pytest.approx(_expected(grid, elev, prior, caps[:1]).eta(), abs=1e-9)
    h.stop_node()
