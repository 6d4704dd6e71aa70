"""yolo_detector node over DDS: georeferenced detections, bad images survived, counted drops."""
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import Image
from sar_interfaces.msg import CameraCapture, DetectionArray, RasterField

from coverage_tracker import sensing
from ros_testlib import RosSession
from sar_common import names
from sar_common.geodesy import PAPER_HOME
from sar_common.grid import GridSpec
from sar_common.presets import camera_spec
from sar_common.ros import qos
from sar_common.ros.conversions import raster_to_msg, seconds_to_time
from sim_uav.camera_render import Person, render_image

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "src" / "yolo_detector" / "config" / "yolo_detector.yaml"
UAV = "uav0"


def _image_msg(rgb, t, encoding="rgb8"):
    m = Image()
    m.header.stamp = seconds_to_time(t)
    m.header.frame_id = names.uav_frame(UAV, names.CAMERA_OPTICAL_FRAME)
    m.height, m.width = rgb.shape[:2]
    m.encoding = encoding
    m.step = m.width * 3
    m.data = rgb.tobytes()
    return m


def _capture(t, seq, cam, yaw, spec):
    c = CameraCapture()
    c.header.stamp = seconds_to_time(t)
    c.header.frame_id = names.MAP_FRAME
    c.uav_id, c.sequence = UAV, seq
    c.camera_pose.position.x, c.camera_pose.position.y, c.camera_pose.position.z = (float(v) for v in cam)
    o = c.camera_pose.orientation
    o.x, o.y, o.z, o.w = sensing.nadir_optical_quaternion(yaw)
    c.camera_model = spec.name
    c.horizontal_fov, c.vertical_fov = spec.horizontal_fov, spec.vertical_fov
    c.image_width, c.image_height = spec.image_width, spec.image_height
    return c


@pytest.fixture()
def harness(tmp_path, ros_domain):
    session = RosSession(ros_domain, "detector_test_driver")
    node = session.node
    got: list[DetectionArray] = []
    node.create_subscription(DetectionArray, names.uav_topic(UAV, names.DETECTIONS), got.append, qos.RELIABLE)
    pubs = {
        "terrain": node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED),
        "image": node.create_publisher(Image, names.uav_topic(UAV, names.CAMERA_IMAGE), qos.RELIABLE),
        "capture": node.create_publisher(CameraCapture, names.uav_topic(UAV, names.CAMERA_CAPTURE), qos.RELIABLE),
    }
    log = tmp_path / "node.log"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), PYTHONPATH=os.pathsep.join(
        [str(ROOT / "src" / "yolo_detector"), str(ROOT / "src" / "sim_uav"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-m", "yolo_detector.detector_node", "--ros-args", "-r", f"__ns:=/{UAV}",
         "--params-file", str(PARAMS), "-p", "backend:=onnxruntime", "-p", "queue_size:=1", "-p", "confidence:=0.3",
         "-p", "stats_period:=1.0", "-p", "capture_wait:=3.0"],
        env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    session.watch(proc, log)
    spin_until = session.spin_until
    try:
        spin_until(lambda: pubs["image"].get_subscription_count() > 0 and pubs["capture"].get_subscription_count() > 0,
                   30.0, "the node's subscriptions")
        yield pubs, got, spin_until, proc, log
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        session.close()


def test_detector_node(harness):
    pubs, got, spin_until, proc, log = harness
    grid = GridSpec(-60.0, -60.0, 2.0, 60, 60)
    X, Y = grid.meshgrid()
    elev = (0.2 * X + 0.1 * Y).astype(np.float32).astype(float)  # sloped ground
    pubs["terrain"].publish(raster_to_msg(grid, elev, "elevation", "m", PAPER_HOME))
    spec = camera_spec("zenmuse_z30")
    yaw = 0.6
    cam = np.array([0.0, 0.0, 22.0])
    rng = np.random.default_rng(1)
    people = [Person(x=float(x), y=float(y), heading=float(h), clothing=int(c), trousers=5)
              for (x, y), h, c in zip(rng.uniform(-7, 7, (4, 2)), rng.uniform(-3, 3, 4), (0, 3, 1, 2))]
    r = render_image(grid, elev, cam, spec, yaw=yaw, people=people, downscale=2, seed=2)
    truth = np.array([p.position for p in r.people if p.labelled])
    everyone = np.array([p.position for p in r.people])  # partly hidden people may be found too
    assert len(truth) >= 3
    # The node needs the terrain before it can georeference: give DDS a moment for the latched sample.
    spin_until(lambda: "terrain" in log.read_text(), 20.0, "terrain received")
    pubs["capture"].publish(_capture(1.0, 1, cam, yaw, spec))
    pubs["image"].publish(_image_msg(r.image, 1.0))
    spin_until(lambda: len(got) >= 1, 60.0, "first DetectionArray")
    msg = got[0]
    assert msg.uav_id == UAV and msg.image_sequence == 1 and (msg.image_width, msg.image_height) == (960, 540)
    assert msg.gsd == pytest.approx(max(r.spec.gsd_cm(22.0)), rel=1e-3)
    dets = [d for d in msg.detections if d.ground_valid]
    assert len(dets) >= 0.75 * len(truth)
    for d in dets:
        p = np.array([d.ground_position.x, d.ground_position.y, d.ground_position.z])
        err = np.min(np.linalg.norm(everyone[:, :2] - p[:2], axis=1))
        assert err < 0.5, err  # people are 0.5 m across: the box centre is on the person
        assert p[2] == pytest.approx(float(grid.sample_bilinear(elev, p[0], p[1])), abs=0.05)
        lat, lon, alt = PAPER_HOME.to_geodetic(p[0], p[1], p[2])
        assert d.latitude == pytest.approx(float(lat), abs=1e-9) and d.longitude == pytest.approx(float(lon), abs=1e-9)

    # Corrupt and wrongly encoded images: clear errors, the node keeps running.
    bad = _image_msg(r.image, 2.0)
    bad.data = bad.data[:-100]
    empty = _image_msg(np.zeros((0, 0, 3), np.uint8), 4.0)
    for k, m in enumerate((bad, _image_msg(r.image, 3.0, encoding="yuv422"), empty)):
        pubs["image"].publish(m)  # one at a time: with queue_size 1 a burst would be dropped instead
        spin_until(lambda: log.read_text().count("rejected:") >= k + 1, 30.0, f"rejection {k + 1}")
    text = log.read_text()
    assert "expected step * height" in text and "unsupported encoding 'yuv422'" in text and "empty image" in text
    # No capture for this stamp: still detected, not georeferenced.
    n = len(got)
    pubs["image"].publish(_image_msg(r.image, 5.0))
    spin_until(lambda: len(got) > n, 60.0, "DetectionArray without capture")
    assert got[-1].detections and not any(d.ground_valid for d in got[-1].detections)
    assert all(math.isnan(d.latitude) for d in got[-1].detections)

    # Flood: 8 images back to back with queue_size 1 -> drops are counted and logged.
    n = len(got)
    for k in range(8):
        pubs["capture"].publish(_capture(10.0 + k, 10 + k, cam, yaw, spec))
        pubs["image"].publish(_image_msg(r.image, 10.0 + k))
    def counts():
        lines = [line for line in log.read_text().splitlines() if "images: received" in line]
        if not lines:
            return {}
        parts = lines[-1].split("images:")[1].split(",")
        return {k: int(v) for k, v in (p.strip().rsplit(" ", 1) for p in parts)}

    # Every image is accounted for: processed, dropped (counted) or rejected.
    spin_until(lambda: counts().get("received") == 13
               and sum(counts()[k] for k in ("processed", "dropped", "rejected")) == 13, 90.0, "all images accounted")
    c = counts()
    assert c["rejected"] == 3 and c["dropped"] >= 1 and c["ungeoreferenced"] == 1
    assert len(got) == c["processed"]
    assert "detector cannot keep up: dropped image" in log.read_text()
    assert proc.poll() is None


def test_a_capture_that_comes_while_the_detector_runs_still_georeferences(new_ros_context):
    """The node detects an image whose capture message has not come (at full size: no GSD),
    and looks the capture up again before georeferencing. The node runs in this process so
    that the test holds the detector until the capture is in: the order is forced, not raced."""
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from wait_testlib import scaled
    from yolo_detector.detector_node import DetectorNode

    context, domain = new_ros_context()
    session = RosSession(domain, "late_capture_driver")
    got = session.collect(DetectionArray, names.uav_topic(UAV, names.DETECTIONS), qos.RELIABLE)
    terrain_pub = session.node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
    image_pub = session.node.create_publisher(Image, names.uav_topic(UAV, names.CAMERA_IMAGE), qos.RELIABLE)
    capture_pub = session.node.create_publisher(CameraCapture, names.uav_topic(UAV, names.CAMERA_CAPTURE),
                                                qos.RELIABLE)
    node = DetectorNode(context=context, namespace=f"/{UAV}", parameter_overrides=[
        Parameter("backend", value="onnxruntime"), Parameter("capture_wait", value=0.0),
        Parameter("publish_debug_image", value=False)])
    detecting, release, gsd_given = threading.Event(), threading.Event(), []
    detect = node.detector.detect

    def held_detect(image, gsd_cm=None):
        gsd_given.append(gsd_cm)
        detecting.set()
        release.wait(scaled(30.0))
        return detect(image, gsd_cm)

    node.detector.detect = held_detect
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        grid = GridSpec(-60.0, -60.0, 2.0, 60, 60)
        elev = np.zeros(grid.shape)
        spec = camera_spec("zenmuse_z30")
        cam = np.array([0.0, 0.0, 22.0])
        people = [Person(x=-3.0, y=1.0, heading=0.3, clothing=0, trousers=5),
                  Person(x=4.0, y=-2.0, heading=1.2, clothing=3, trousers=5)]
        r = render_image(grid, elev, cam, spec, yaw=0.0, people=people, downscale=2, seed=3)
        session.wait_for_subscribers([terrain_pub, image_pub, capture_pub], 30.0)
        terrain_pub.publish(raster_to_msg(grid, elev, "elevation", "m", PAPER_HOME))
        session.spin_until(lambda: node._terrain is not None, 20.0, "the terrain at the node")
        image_pub.publish(_image_msg(r.image, 7.0))
        session.spin_until(detecting.is_set, 30.0, "the detector to start on the image")
        assert gsd_given == [None]  # no capture yet: detected at full size
        capture_pub.publish(_capture(7.0, 42, cam, 0.0, spec))
        session.spin_until(lambda: node._capture_for(seconds_to_time(7.0), wait=False) is not None, 20.0,
                           "the capture at the node")
        release.set()
        session.spin_until(lambda: got, 60.0, "the DetectionArray")
    finally:
        release.set()
        stop.set()
        spinner.join()
        node.close()
        executor.shutdown()
        node.destroy_node()
        session.close()
    msg = got[0]
    assert msg.image_sequence == 42 and msg.gsd == pytest.approx(max(r.spec.gsd_cm(22.0)), rel=1e-3)
    assert msg.camera_pose.position.z == 22.0
    assert msg.detections and all(d.ground_valid for d in msg.detections)
    assert node.counts["ungeoreferenced"] == 0
