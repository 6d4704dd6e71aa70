"""yolo_detector node: tiled YOLO person detection on a UAV's camera images, georeferenced.

Run inside the UAV's namespace (``--ros-args -r __ns:=/uav0``). Inputs: ``camera/image_raw``
(sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8 or mono8), ``camera/capture``
(sar_interfaces/CameraCapture: pose and FOV at exposure, matched to the image by stamp)
and ``/terrain/elevation`` (latched DEM with the geodetic anchor); ``camera/camera_info``
is used only to cross-check the image size. Outputs: ``detections``
(sar_interfaces/DetectionArray: pixel boxes, scores, and the ground position where the ray
through the box centre meets the DEM, in ENU and WGS84) and ``detections/image``
(annotated debug image, if ``publish_debug_image``).

Keeping up: images go into a bounded queue (``queue_size``) served by one worker thread.
When the detector is slower than the camera the oldest waiting image is dropped, counted
and logged (``dropped``); nothing else is ever skipped silently. Images that cannot be
decoded (wrong encoding, size mismatch, empty) are logged and counted as ``rejected``;
the node keeps running. An image without a matching capture (within
``capture_wait`` wall seconds) or before the terrain arrives is still detected, published
with ``ground_valid = false`` for every detection, and counted as ``ungeoreferenced``.
"""
from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from typing import NamedTuple

import numpy as np
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from sar_interfaces.msg import CameraCapture, Detection, DetectionArray, RasterField

from sar_common import names
from sar_common.presets import CameraSpec
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.ros import qos
from sar_common.ros.conversions import take_raster
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass

from yolo_detector import offline_env  # noqa: F401 - before ultralytics
from yolo_detector.detector import DetectorError, PersonDetector, draw_detections
from yolo_detector.node_config import DetectorNodeConfig
from coverage_tracker.camera_geometry import boxes_to_ground, enu_to_geodetic, nadir_gsd_cm

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
_CAPTURES_KEPT = 200


def image_from_msg(msg: Image) -> np.ndarray:
    """RGB uint8 ``(H, W, 3)`` array of an Image message; ValueError with the reason otherwise."""
    enc = msg.encoding.lower()
    if enc not in _CHANNELS:
        raise ValueError(f"unsupported encoding {msg.encoding!r} (use one of {', '.join(_CHANNELS)})")
    h, w, ch = int(msg.height), int(msg.width), _CHANNELS[enc]
    if h == 0 or w == 0:
        raise ValueError(f"empty image ({w} x {h})")
    if msg.step < w * ch:
        raise ValueError(f"step {msg.step} < width * channels = {w * ch}")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size != msg.step * h:
        raise ValueError(f"data has {data.size} bytes, expected step * height = {msg.step * h}")
    arr = data.reshape(h, msg.step)[:, : w * ch].reshape(h, w, ch)
    if enc == "mono8":
        return np.repeat(arr, 3, axis=2)
    if enc.startswith("bgr"):
        arr = arr[..., 2::-1]
    return np.ascontiguousarray(arr[..., :3])


def image_to_msg(image: np.ndarray, header) -> Image:
    msg = Image()
    msg.header = header
    msg.height, msg.width = int(image.shape[0]), int(image.shape[1])
    msg.encoding = "rgb8"
    msg.step = msg.width * 3
    msg.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    return msg


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class _View(NamedTuple):
    """Where an image looked: its camera, the terrain under it, its nadir GSD [cm/px]."""

    spec: CameraSpec
    camera: np.ndarray       # (3,) ENU
    rotation: np.ndarray     # optical frame in ENU
    grid: GridSpec
    elevation: np.ndarray
    anchor: GeoAnchor
    gsd: float               # NaN where the terrain under the camera is unknown


def _camera_view(capture: CameraCapture, terrain: tuple, shape: tuple[int, ...]) -> _View:
    """The view of an image of ``shape`` from its capture message and ``(grid, elevation, anchor)``."""
    from coverage_tracker.sensing import camera_spec_from, rotation_from_quaternion

    grid, elevation, anchor = terrain
    spec = camera_spec_from(capture.horizontal_fov, capture.vertical_fov, shape[1], shape[0])
    p, o = capture.camera_pose.position, capture.camera_pose.orientation
    cam = np.array([p.x, p.y, p.z])
    ground_z = float(grid.sample_bilinear(elevation, cam[0], cam[1])) if grid.contains(cam[0], cam[1]) else math.nan
    gsd = float(nadir_gsd_cm(spec, cam[2] - ground_z)) if math.isfinite(ground_z) else math.nan
    return _View(spec, cam, rotation_from_quaternion([o.x, o.y, o.z, o.w]), grid, elevation, anchor, gsd)


class DetectorNode(Node):
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((DetectorNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__("yolo_detector", **kwargs)
        c: DetectorNodeConfig = declare_dataclass(self, DetectorNodeConfig)
        self.uav_id = c.uav_id
        self.queue_size = c.queue_size
        self.capture_wait = c.capture_wait
        self.publish_debug = c.publish_debug_image
        self.stats_period = c.stats_period
        backend, conf, tile, overlap, batch = c.backend, c.confidence, c.tile_size, c.min_overlap, c.batch_size
        try:
            self.detector = PersonDetector(c.model_path or None, backend=backend, confidence=conf, iou=c.iou,
                                           batch=batch, tile=tile, min_overlap=overlap, threads=c.threads or None,
                                           inference_gsd_cm=c.inference_gsd_cm)
        except DetectorError as exc:
            raise ParameterError(str(exc)) from exc
        self.get_logger().info(f"model {self.detector.model_path} ({backend}), confidence {conf}, "
                               f"tiles {tile} px with >= {overlap} px overlap, batch {batch}, images finer than "
                               f"{c.inference_gsd_cm:g} cm/px downscaled to it")
        self.counts = {"received": 0, "processed": 0, "dropped": 0, "rejected": 0, "ungeoreferenced": 0}
        self._lock = threading.Condition()
        self._queue: deque = deque()
        self._captures: OrderedDict[int, CameraCapture] = OrderedDict()
        self._terrain = None  # (grid, elevation, anchor)
        self._info_size = None
        self._stop = threading.Event()
        self.pub = self.create_publisher(DetectionArray, names.DETECTIONS, qos.RELIABLE)
        self.pub_image = self.create_publisher(Image, names.DETECTIONS_IMAGE, qos.RELIABLE)
        self.create_subscription(Image, names.CAMERA_IMAGE, self._on_image, qos.RELIABLE)
        self.create_subscription(CameraInfo, names.CAMERA_INFO, self._on_info, qos.RELIABLE)
        self.create_subscription(CameraCapture, names.CAMERA_CAPTURE, self._on_capture, qos.RELIABLE)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)
        self.create_timer(float(self.stats_period), self._log_stats)
        self._worker = threading.Thread(target=self._run, name="yolo_worker", daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ inputs
    def _on_terrain(self, msg: RasterField) -> None:
        grid = take_raster(msg, self._set_terrain, self.get_logger(), "terrain")
        if grid is not None:
            self.get_logger().info(f"terrain {grid.width} x {grid.height} cells at {grid.resolution} m")

    def _set_terrain(self, grid: GridSpec, elevation: np.ndarray, anchor: GeoAnchor) -> None:
        with self._lock:
            self._terrain = (grid, elevation.astype(float), anchor)

    def _on_info(self, msg: CameraInfo) -> None:
        self._info_size = (int(msg.width), int(msg.height))

    def _on_capture(self, msg: CameraCapture) -> None:
        with self._lock:
            self._captures[_stamp_ns(msg.header.stamp)] = msg
            while len(self._captures) > _CAPTURES_KEPT:
                self._captures.popitem(last=False)
            self._lock.notify_all()

    def _on_image(self, msg: Image) -> None:
        with self._lock:
            self.counts["received"] += 1
            if len(self._queue) >= self.queue_size:
                old = self._queue.popleft()
                self.counts["dropped"] += 1
                self.get_logger().warning(
                    f"detector cannot keep up: dropped image stamped {old.header.stamp.sec}.{old.header.stamp.nanosec:09d} "
                    f"({self.counts['dropped']} dropped of {self.counts['received']})",
                    throttle_duration_sec=5.0)
            self._queue.append(msg)
            self._lock.notify_all()

    # ------------------------------------------------------------------ worker
    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if not self._queue:
                    self._lock.wait(timeout=0.2)
                    continue
                msg = self._queue.popleft()
            try:
                self._process(msg)
            except Exception as exc:  # noqa: BLE001 - one bad image must not stop the node
                with self._lock:
                    self.counts["rejected"] += 1
                self.get_logger().error(f"image stamped {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} "
                                        f"rejected: {exc}")

    def _capture_for(self, stamp, wait: bool = True) -> CameraCapture | None:
        """The capture message stamped ``stamp``, waited for up to ``capture_wait`` if ``wait``."""
        key = _stamp_ns(stamp)
        deadline = time.monotonic() + (float(self.capture_wait) if wait else 0.0)
        with self._lock:
            while key not in self._captures and time.monotonic() < deadline and not self._stop.is_set():
                self._lock.wait(timeout=max(0.0, min(0.05, deadline - time.monotonic())))
            return self._captures.get(key)

    def _view(self, stamp, shape: tuple[int, ...], wait: bool) -> tuple[CameraCapture | None, _View | None]:
        """The image's capture message (None: none with its stamp) and, with the terrain, its view."""
        capture = self._capture_for(stamp, wait)
        with self._lock:
            terrain = self._terrain
        return capture, (_camera_view(capture, terrain, shape) if capture is not None and terrain is not None else None)

    def _process(self, msg: Image) -> None:
        image = image_from_msg(msg)
        # the capture first, where it comes in time: its GSD selects the inference scale
        capture, view = self._view(msg.header.stamp, image.shape, wait=True)
        det = self.detector.detect(image, view.gsd if view is not None else None)
        if view is None:  # the capture (or the terrain) may have come while the detector ran
            capture, view = self._view(msg.header.stamp, image.shape, wait=False)
        out = DetectionArray()
        out.header = msg.header
        out.uav_id = self.uav_id
        out.image_width, out.image_height = image.shape[1], image.shape[0]
        if capture is not None:
            out.image_sequence = int(capture.sequence)
            out.camera_pose = capture.camera_pose
        out.gsd = view.gsd if view is not None else float("nan")
        pts = np.full((len(det), 3), np.nan)
        valid = np.zeros(len(det), dtype=bool)
        lla = np.full((len(det), 3), np.nan)
        if view is not None:
            if len(det):
                pts, valid = boxes_to_ground(det.boxes, view.spec, view.camera, view.rotation, view.grid,
                                             view.elevation)
                if valid.any():
                    lla[valid] = enu_to_geodetic(view.anchor, pts[valid])
        else:
            with self._lock:
                self.counts["ungeoreferenced"] += 1
            why = "no capture message with its stamp" if capture is None else "no terrain yet"
            self.get_logger().warning(f"image {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} not georeferenced: "
                                      f"{why}", throttle_duration_sec=5.0)
        for k in range(len(det)):
            d = Detection()
            d.x_min, d.y_min, d.x_max, d.y_max = (float(v) for v in det.boxes[k])
            d.score = float(det.scores[k])
            d.class_id = int(det.classes[k])
            d.class_name = det.class_name(det.classes[k])
            d.ground_valid = bool(valid[k])
            if valid[k]:
                d.ground_position.x, d.ground_position.y, d.ground_position.z = (float(v) for v in pts[k])
                d.latitude, d.longitude, d.altitude = (float(v) for v in lla[k])
            else:
                d.ground_position.x = d.ground_position.y = d.ground_position.z = float("nan")
                d.latitude = d.longitude = d.altitude = float("nan")
            out.detections.append(d)
        self.pub.publish(out)
        if self.publish_debug and self.pub_image.get_subscription_count() > 0:
            self.pub_image.publish(image_to_msg(draw_detections(image, det), msg.header))
        with self._lock:
            self.counts["processed"] += 1
        self.get_logger().debug(f"{len(det)} detections in {det.seconds:.2f} s ({det.tiles} tiles)")

    def _log_stats(self) -> None:
        with self._lock:
            c = dict(self.counts)
        self.get_logger().info("images: " + ", ".join(f"{k} {v}" for k, v in c.items()))

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        self._worker.join(timeout=5.0)
        self._log_stats()


def main(args: list[str] | None = None) -> int:
    # two threads: an image's callback must not hold up the watchdog and the parameter services
    return run_node(DetectorNode, "yolo_detector", args, executor_factory=lambda: MultiThreadedExecutor(num_threads=2))


if __name__ == "__main__":
    raise SystemExit(main())
