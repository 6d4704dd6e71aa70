"""sim_uav: N simulated multirotors in one process, the graph's lockstep time source.

One step of ``dt`` (docs/ARCHITECTURE.md, "Simulated time and lockstep"):

1. advance every vehicle to ``t_k`` with the setpoint it holds (:mod:`sim_uav.kinematics`);
2. publish the camera captures that fell due in ``(t_{k-1}, t_k]`` (stamps: exact
   multiples of the capture interval, pose interpolated exactly inside the step) and, with
   ``wait_for_coverage_ack``, wait until ``/search/status`` reports ``images >=`` the
   captures sent for that UAV;
3. publish ``/clock = t_k``, then per UAV ``odom``, ``pose`` and one ``/tf`` message;
4. (``lockstep``) wait until every UAV's ``setpoint/velocity`` with ``header.stamp == t_k``
   arrived; older stamps are ignored, newer ones are errors (logged once).

Every wait is bounded by ``lockstep_timeout`` wall seconds; on a timeout the missing
party is logged and counted and the vehicle brakes towards hover: it keeps its last
setpoint, capped at its current velocity, decaying with ``setpoint_decay_time``. Without ``lockstep`` the sim runs free, paced by
``real_time_factor`` (0: as fast as it can), flying the latest setpoint of each UAV.

Ground link (``ground_link_timeout`` > 0, set by the onboard role when the coverage node is
on another host): an acknowledgement not come while ``/search/status`` (repeated every
second by the coverage node) has been silent for that many wall seconds means the ground
is unreachable (once it has been heard: before the first status the acknowledgement waits
are bounded by ``lockstep_timeout`` as on one host). The sim then stops waiting for acknowledgements and keeps the lockstep
with its own controllers only, so simulated time runs on through a link cut as a real
flight's would; the captures stay in their writers' transient-local history and reach the
ground once the link is back. The first status heard again ends it: from then on each
capture waits again for every capture sent to be acknowledged, the held ones included.
Both transitions go to ``/mission/events`` (``ground_link_lost``, ``ground_link_restored``).

Outputs per UAV (under ``/<uav>``):

- ``odom`` (nav_msgs/Odometry): ``header.frame_id = map`` (``odom`` coincides with
  ``map`` in simulation), ``child_frame_id = <uav>/base_link``; the pose is in map; the
  twist is in the child frame as nav_msgs and REP-105 define it (x forward, y left,
  z up; ``angular.z`` = yaw rate). Rotate it by the yaw to get the ENU velocity.
- ``pose`` (PoseStamped, map).
- ``camera/capture`` (sar_interfaces/CameraCapture): optical-frame pose in map, see
  :mod:`sim_uav.frames` for the camera axes (image width across track).
- ``/tf``: ``map -> <uav>/base_link``; ``/tf_static``: ``map -> odom`` (identity) and
  ``<uav>/base_link -> <uav>/camera_optical`` (nadir).

Setpoints (``setpoint/velocity``, TwistStamped): linear = ENU velocity with
``header.frame_id`` ``map`` (or empty); ``<uav>/base_link`` is accepted too and rotated
by the current yaw. ``angular.z`` = yaw rate. NaN/inf setpoints fly hover and are counted.

Camera images (``publish_images``, off by default): at each capture the camera's view is
rendered (:mod:`sim_uav.camera_render`, resolution divided by ``image_downscale``, same
FOV so the GSD is ``downscale`` times the preset's) and ``camera/image_raw``
(sensor_msgs/Image, rgb8) and ``camera/camera_info`` are published with the capture's
stamp, before its ``camera/capture`` (which then gives the rendered resolution, so the
coverage model assumes the GSD the detector sees). The render runs inside the step, so the lockstep
simply takes longer; with images off nothing is rendered.

People (:mod:`sim_uav.people`, seeded by ``people_seed``): placed once ``/search/area``
arrives, uniformly in its zones in proportion to their expected people, plus operators at
home; their ground truth is published on ``/evaluation/people`` (PoseArray, latched, map
frame, z on the terrain) and again every ``ground_truth_period`` while they walk. It is
for evaluation only: nothing in the search reads it.

The dynamics never read the wall clock: with ``lockstep`` a given seed and sequence of
setpoints give bit-identical trajectories.
"""
from __future__ import annotations

import array
import json
import math
import sys
import time
from dataclasses import replace

import numpy as np
import rclpy
from rclpy.duration import Duration
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
from rosgraph_msgs.msg import Clock
from sar_interfaces.msg import CameraCapture, RasterField, SearchArea, SearchStatus
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from sar_common import names, presets
from sar_common.ros import qos
from sar_common.ros.conversions import polygon_from_msg, raster_from_msg
from sar_common.ros.params import ParameterError, declare
from sim_uav import frames
from sim_uav import people as people_model
from sim_uav.fast_wait import ShutdownRequested, SubscriptionWaiter
from sim_uav.camera_render import scaled_spec
from sim_uav.kinematics import HOVER, Setpoint, VehicleState, interpolate, sanitize_setpoint, step
from sim_uav.world import due_captures, ground_height, terrain_block_max

try:  # tf2_msgs is part of every ROS install but not of the PyPI wheels
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

NS = 1_000_000_000
LOG_FIRST = 5          # log this many of each kind of repeated fault, then every LOG_EVERY-th
LOG_EVERY = 100
# After the controllers matched, let discovery finish in the other direction too
# (their setpoint writers matching our readers) so the first setpoint is not lost.
DISCOVERY_SETTLE = 0.5   # [wall s]
# Every this many steps, /mission/events gets the loop's mean wall time per phase ("phases").
PHASE_EVENT_STEPS = 500
CLOSE_ACK_TIMEOUT_S = 3.0  # [wall s] at most, at the end, for readers to acknowledge the last samples


def _ns_to_time(ns: int) -> Time:
    return Time(sec=ns // NS, nanosec=ns % NS)


def _stamp_ns(stamp: Time) -> int:
    return stamp.sec * NS + stamp.nanosec


def _per_uav(values: list, count: int, what: str) -> list:
    """A list given once for all UAVs or once per UAV."""
    if len(values) == 1:
        return list(values) * count
    if len(values) != count:
        raise ParameterError(f"parameter '{what}': give 1 value or one per UAV ({count}), got {len(values)}")
    return list(values)


def _should_log(count: int) -> bool:
    return count <= LOG_FIRST or count % LOG_EVERY == 0


class _Vehicle:
    """Everything the sim keeps for one UAV."""

    def __init__(self, uav_id: str, limits: presets.UavLimits, camera: presets.CameraSpec,
                 interval_ns: int, offset: tuple[float, float]) -> None:
        self.uav_id = uav_id
        self.limits = limits
        self.camera = camera
        self.interval_ns = interval_ns
        self.offset = offset
        self.base_link = names.uav_frame(uav_id, names.BASE_LINK)
        self.camera_frame = names.uav_frame(uav_id, names.CAMERA_OPTICAL_FRAME)
        self.state = VehicleState()
        self.prev_state = VehicleState()
        self.held = HOVER                 # setpoint flown over the next step
        self.answered_ns = -1             # stamp of the last accepted setpoint
        self.answered_wall = 0.0
        self.captures_sent = 0
        self.images_acked = 0
        self.images_rendered = 0
        self.next_capture = 1             # index j of the next capture at j * interval
        # counters
        self.setpoint_timeouts = 0
        self.ack_timeouts = 0
        self.rejected_setpoints = 0
        self.stale_setpoints = 0
        self.future_setpoints = 0
        self.bad_frame_setpoints = 0
        # ROS entities, set by the node
        self.odom_pub = None
        self.pose_pub = None
        self.capture_pub = None
        self.image_pub = None
        self.info_pub = None
        self.setpoint_sub = None
        self.odom_msg = Odometry()
        self.pose_msg = PoseStamped()
        self.tf_msg = TransformStamped()

    def counters(self) -> dict:
        return {
            "captures": self.captures_sent,
            "images_rendered": self.images_rendered,
            "images_acked": self.images_acked,
            "setpoint_timeouts": self.setpoint_timeouts,
            "ack_timeouts": self.ack_timeouts,
            "rejected_setpoints": self.rejected_setpoints,
            "stale_setpoints": self.stale_setpoints,
            "future_setpoints": self.future_setpoints,
            "bad_frame_setpoints": self.bad_frame_setpoints,
        }


def camera_info(spec: presets.CameraSpec, frame_id: str) -> CameraInfo:
    """CameraInfo of an ideal pinhole ``spec`` (the rendered, possibly downscaled camera).

    ROS (OpenCV) pixel coordinates put pixel centres on integers, so the centred principal
    point is at ``((w - 1) / 2, (h - 1) / 2)``; ``fx = (w / 2) / tan(hfov / 2)``.
    """
    w, h = int(spec.image_width), int(spec.image_height)
    fx = (w / 2.0) / math.tan(spec.horizontal_fov / 2.0)
    fy = (h / 2.0) / math.tan(spec.vertical_fov / 2.0)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    info = CameraInfo()
    info.header.frame_id = frame_id
    info.width, info.height = w, h
    info.distortion_model = "plumb_bob"
    info.d = [0.0] * 5
    info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return info


class SimUav(Node):
    """The simulator node; :meth:`run` is its loop.

    It is not spun by an executor: :class:`SubscriptionWaiter` dispatches its subscriptions
    (a lockstep step must cost well under a millisecond), so it offers no parameter or
    type-description services.
    """

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("start_parameter_services", False)
        overrides = list(kwargs.pop("parameter_overrides", None) or [])
        overrides.append(Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False))
        super().__init__("sim_uav", parameter_overrides=overrides, **kwargs)
        self._read_parameters()
        self._terrain = None              # (GridSpec, values)
        self._terrain_revision = None
        self._block_max: list[list[float]] = [[math.inf]]
        self._now_ns = 0
        self._step = 0
        self._phases = {"work": 0.0, "wait_ack": 0.0, "wait_setpoints": 0.0}  # [wall s] summed over steps

        self._clock_pub = self.create_publisher(Clock, names.CLOCK, qos.RELIABLE)
        self._events_pub = self.create_publisher(String, names.MISSION_EVENTS, qos.LATCHED)
        self._tf_pub = self._tf_static_pub = None
        if self._publish_tf:
            if TFMessage is None:
                self.get_logger().warning("tf2_msgs is not installed: /tf and /tf_static are not published")
            else:
                self._tf_pub = self.create_publisher(TFMessage, "/tf", qos.RELIABLE)
                self._tf_static_pub = self.create_publisher(TFMessage, "/tf_static", qos.LATCHED)

        self._status_sub = self.create_subscription(SearchStatus, names.SEARCH_STATUS, self._on_status, qos.RELIABLE)
        self._people: list = []
        self._people_placed = False
        self._walking = False
        self._gt_next_ns = 0
        self._gt_pub = self.create_publisher(PoseArray, names.PEOPLE_GROUND_TRUTH, qos.LATCHED)
        subs = [
            self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED),
            self._status_sub,
            self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED),
        ]
        for v in self._vehicles:
            v.odom_pub = self.create_publisher(Odometry, names.uav_topic(v.uav_id, names.ODOMETRY), qos.RELIABLE)
            v.pose_pub = self.create_publisher(PoseStamped, names.uav_topic(v.uav_id, names.POSE), qos.RELIABLE)
            v.capture_pub = self.create_publisher(
                CameraCapture, names.uav_topic(v.uav_id, names.CAMERA_CAPTURE), qos.CAPTURES)
            if self._images:
                v.image_pub = self.create_publisher(Image, names.uav_topic(v.uav_id, names.CAMERA_IMAGE), qos.RELIABLE)
                v.info_pub = self.create_publisher(
                    CameraInfo, names.uav_topic(v.uav_id, names.CAMERA_INFO), qos.RELIABLE)
            v.setpoint_sub = self.create_subscription(
                TwistStamped, names.uav_topic(v.uav_id, names.SETPOINT),
                lambda msg, vehicle=v: self._on_setpoint(vehicle, msg), qos.RELIABLE)
            subs.append(v.setpoint_sub)
            v.odom_msg.header.frame_id = names.MAP_FRAME
            v.odom_msg.child_frame_id = v.base_link
            v.pose_msg.header.frame_id = names.MAP_FRAME
            v.tf_msg.header.frame_id = names.MAP_FRAME
            v.tf_msg.child_frame_id = v.base_link
        self._waiter = SubscriptionWaiter(self, subs)
        self._clock_msg = Clock()
        self.get_logger().info(
            f"{len(self._vehicles)} UAV(s) {[v.uav_id for v in self._vehicles]}, dt {self._dt_ns / NS} s, "
            f"lockstep {self._lockstep} (timeout {self._timeout} s), coverage ack {self._wait_ack}, "
            f"max sim time {self._max_ns / NS or 'unlimited'}; waiting for {names.TERRAIN_ELEVATION}")

    # ------------------------------------------------------------------ parameters
    def _read_parameters(self) -> None:
        ids = list(declare(self, "uav_ids", ["uav0"], "UAV ids (namespaces), one vehicle each"))
        if not ids:
            raise ParameterError("parameter 'uav_ids' is empty")
        for uav in ids:
            try:
                names.uav_namespace(uav)
            except ValueError as exc:
                raise ParameterError(f"parameter 'uav_ids': {exc}") from exc
        if len(set(ids)) != len(ids):
            raise ParameterError(f"parameter 'uav_ids' has duplicates: {ids}")
        n = len(ids)
        uav_presets = _per_uav(list(declare(
            self, "uav_presets", ["matrice_210_v2"], "UAV presets (Table 2), one for all or one per UAV")),
            n, "uav_presets")
        cam_presets = _per_uav(list(declare(
            self, "camera_presets", ["zenmuse_x5s"], "camera presets (Table 3), one for all or one per UAV")),
            n, "camera_presets")
        intervals = _per_uav(list(declare(
            self, "capture_interval", [0.0],
            "seconds between images, one for all or one per UAV; <= 0 takes the camera preset's")),
            n, "capture_interval")
        offsets = [float(o) for o in declare(
            self, "start_offsets", [0.0, 0.0],
            "start (dx, dy) of each UAV from the home point [m], flat list; UAVs without a pair "
            "start at (i * start_spacing, 0)")]
        if len(offsets) % 2:
            raise ParameterError(f"parameter 'start_offsets' needs (dx, dy) pairs, got {len(offsets)} values")
        spacing = declare(self, "start_spacing", 5.0, "east spacing of UAVs without a start offset [m]",
                          min_value=0.0, max_value=1e4)
        self._start_height = declare(self, "start_height", 0.0,
                                     "start height above the ground at each start point [m] (0: on the ground)",
                                     min_value=0.0, max_value=5000.0)
        self._start_yaw = declare(self, "start_yaw", 0.0, "start heading, ENU yaw [rad]",
                                  min_value=-math.pi, max_value=math.pi)
        dt = declare(self, "dt", 0.1, "simulation step [s]", min_value=1e-3, max_value=1.0)
        self._dt_ns = int(round(dt * NS))
        self._tau = declare(self, "velocity_time_constant", 0.7,
                            "first-order time constant of the velocity response [s]", min_value=0.05, max_value=10.0)
        self._seed = declare(self, "seed", 0, "seed of the odometry noise generator", min_value=0)
        self._noise_std = declare(self, "odometry_noise_std", 0.0,
                                  "std of the position noise added to odom/pose only (not the camera) [m]",
                                  min_value=0.0, max_value=100.0)
        self._lockstep = declare(self, "lockstep", True, "wait for every controller's setpoint each step")
        self._timeout = declare(self, "lockstep_timeout", 10.0,
                                "longest wait for a setpoint or a coverage acknowledgement [wall s]",
                                min_value=1e-3, max_value=3600.0)
        self._startup_timeout = declare(self, "startup_timeout", 30.0,
                                        "longest wait for the controllers to appear before the first step [wall s]",
                                        min_value=0.0, max_value=3600.0)
        self._rtf = declare(self, "real_time_factor", 0.0,
                            "pace of the free-running sim (lockstep false): 0 = as fast as possible",
                            min_value=0.0, max_value=1e6)
        max_time = declare(self, "max_sim_time", 0.0, "stop after this simulated time [s] (0: unlimited)",
                           min_value=0.0, max_value=1e7)
        self._max_ns = int(round(max_time * NS))
        self._wait_ack = declare(self, "wait_for_coverage_ack", True,
                                 "after each capture wait until /search/status acknowledges it")
        self._link_timeout = declare(self, "ground_link_timeout", 0.0,
                                     "wall seconds of /search/status silence, while an acknowledgement is awaited, "
                                     "that mean the ground is unreachable (then only the local lockstep); 0 = off",
                                     min_value=0.0, max_value=600.0)
        self._lost_rtf = declare(self, "ground_link_loss_real_time_factor", 1.0,
                                 "pace of simulated time while the ground is unreachable (a cut of so many wall "
                                 "seconds lasts as long in flight); 0 = as fast as possible", min_value=0.0,
                                 max_value=1000.0)
        self._ground_lost = False
        self._status_wall: float | None = None  # [monotonic s] last status; None: the ground not heard yet
        self._lost_wall, self._lost_ns = 0.0, 0
        self._decay = declare(self, "setpoint_decay_time", 1.0,
                              "time constant of the decay to hover of a setpoint not renewed in time [s]",
                              min_value=0.0, max_value=1e3)
        self._publish_tf = declare(self, "publish_tf", True, "publish /tf and /tf_static")
        self._images = declare(self, "publish_images", False,
                               "render and publish camera/image_raw + camera_info at each capture")
        self._downscale = declare(self, "image_downscale", 8.0,
                                  "rendered resolution = camera preset's / this (same FOV, GSD x this)",
                                  min_value=1.0, max_value=256.0)
        self._people_total = declare(self, "people_total", people_model.DEFAULT_TOTAL,
                                     "people spread over the zones in proportion to their expected people",
                                     min_value=0, max_value=100_000)
        self._operators = declare(self, "people_operators", people_model.DEFAULT_OPERATORS,
                                  "operators standing at the home point", min_value=0, max_value=100)
        self._people_seed = declare(self, "people_seed", 0, "seed of the people placement and the ground texture",
                                    min_value=0)
        self._walk_speed = declare(self, "people_walk_speed", 0.0,
                                   "largest walking speed of the people [m/s] (0: still)",
                                   min_value=0.0, max_value=3.0)
        self._image_reader = declare(self, "wait_for_image_subscriber", "",
                                     "before the first step, wait (startup_timeout) for a node of this name "
                                     "to subscribe to every UAV's images ('' = do not wait)")
        self._recorder = declare(self, "wait_for_recorder", "",
                                 "before the first step, wait (startup_timeout) for a node of this name to "
                                 "subscribe to the clock and every UAV's odometry, pose and captures, so that "
                                 "a recording starts with step 0 ('' = do not wait)")
        self._gt_period = declare(self, "ground_truth_period", 5.0,
                                  "sim seconds between ground-truth updates while people walk",
                                  min_value=0.1, max_value=3600.0)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warning("use_sim_time is true, but sim_uav is the clock source: set it false")

        self._vehicles: list[_Vehicle] = []
        for i, uav in enumerate(ids):
            try:
                limits = presets.uav_limits(uav_presets[i])
                camera = presets.camera_spec(cam_presets[i])
            except KeyError as exc:
                raise ParameterError(f"UAV {uav}: {exc.args[0]}") from exc
            interval = float(intervals[i]) if float(intervals[i]) > 0.0 else camera.capture_interval
            interval_ns = int(round(interval * NS))
            if interval_ns <= 0 or not math.isfinite(interval):
                raise ParameterError(f"UAV {uav}: capture interval must be positive, got {interval}")
            offset = (offsets[2 * i], offsets[2 * i + 1]) if 2 * i + 1 < len(offsets) else (i * spacing, 0.0)
            if not all(math.isfinite(o) for o in offset):
                raise ParameterError(f"UAV {uav}: start offset must be finite, got {offset}")
            self._vehicles.append(_Vehicle(uav, limits, camera, interval_ns, offset))
        self._rng = np.random.default_rng(self._seed)

    # ------------------------------------------------------------------ callbacks
    def _on_terrain(self, msg: RasterField) -> None:
        try:
            grid, values = raster_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed terrain: {exc}")
            return
        if not np.isfinite(values).any():
            self.get_logger().error("ignoring terrain without a single finite cell")
            return
        self._terrain = (grid, values)
        self._terrain_revision = msg.revision
        self._block_max = terrain_block_max(values)
        self.get_logger().info(
            f"terrain {grid.width} x {grid.height} cells at {grid.resolution} m (revision {msg.revision})")

    def _on_area(self, msg: SearchArea) -> None:
        """Place the people in the zones (once; a re-sent area does not move them)."""
        if self._people_placed:
            return
        try:
            zones = [people_model.ZoneSpec(z.name, polygon_from_msg(z.polygon), float(z.people)) for z in msg.zones]
            placed = people_model.place_people(zones, self._people_total, self._operators, self._people_seed,
                                               self._walk_speed)
        except ValueError as exc:
            self.get_logger().error(f"cannot place people in {names.SEARCH_AREA}: {exc}; no people simulated")
            return
        self._people, self._people_placed = placed, True
        self._walking = people_model.any_walking(placed)
        counts = {}
        for p in placed:
            counts[p.zone] = counts.get(p.zone, 0) + 1
        self.get_logger().info(f"{len(placed)} people placed (seed {self._people_seed}): {counts}")
        if self._terrain is not None:
            self._publish_ground_truth()

    def _publish_ground_truth(self) -> None:
        """All people at the current sim time, z on the terrain (NaN where there is none)."""
        msg = PoseArray()
        msg.header.stamp = _ns_to_time(self._now_ns)
        msg.header.frame_id = names.MAP_FRAME
        t = self._now_ns / NS
        for x, y in people_model.positions(self._people, t):
            pose = Pose()
            pose.position.x, pose.position.y = float(x), float(y)
            z = self._ground(float(x), float(y)) if self._terrain is not None else math.nan
            pose.position.z = z if math.isfinite(z) else math.nan
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        self._gt_pub.publish(msg)
        self._gt_next_ns = self._now_ns + int(round(self._gt_period * NS))

    def _publish_image(self, v: _Vehicle, t_ns: int, position: tuple[float, float, float], q) -> None:
        """Render the capture's view and publish Image and CameraInfo stamped ``t_ns``."""
        from sim_uav.camera_render import render_image

        grid, values = self._terrain
        stamp = _ns_to_time(t_ns)
        try:
            result = render_image(grid, values, position, v.camera, orientation=q, people=self._people,
                                  time=t_ns / NS, seed=self._people_seed, downscale=self._downscale)
        except ValueError as exc:
            self.get_logger().error(f"{v.uav_id}: image at t={t_ns / NS:.3f} s not rendered: {exc}")
            return
        image = np.ascontiguousarray(result.image, dtype=np.uint8)
        h, w = image.shape[:2]
        img = Image()
        img.header.stamp = stamp
        img.header.frame_id = v.camera_frame
        img.height, img.width = h, w
        img.encoding = "rgb8"
        img.step = 3 * w
        data = array.array("B")
        data.frombytes(image.tobytes())
        img.data = data
        info = camera_info(result.spec, v.camera_frame)
        info.header.stamp = stamp
        v.image_pub.publish(img)
        v.info_pub.publish(info)
        v.images_rendered += 1

    def _on_status(self, msg: SearchStatus) -> None:
        self._status_wall = time.monotonic()
        if self._ground_lost:
            self._ground_lost = False
            self.get_logger().warning(f"ground link restored at t={self._now_ns / NS:.3f} s: waiting for the "
                                      "coverage acknowledgements again (the held captures included)")
            self._event("ground_link_restored", captures_sent={v.uav_id: v.captures_sent for v in self._vehicles},
                        acknowledged={e.uav_id: int(e.images) for e in msg.uavs})
        for entry in msg.uavs:
            for v in self._vehicles:
                if v.uav_id == entry.uav_id:
                    v.images_acked = int(entry.images)

    def _on_setpoint(self, v: _Vehicle, msg: TwistStamped) -> None:
        stamp = _stamp_ns(msg.header.stamp)
        if self._lockstep:
            if stamp < self._now_ns:
                v.stale_setpoints += 1
                return
            if stamp > self._now_ns:
                v.future_setpoints += 1
                if v.future_setpoints == 1:
                    self.get_logger().error(
                        f"{v.uav_id}: setpoint stamped {stamp / NS:.3f} s is ahead of the sim "
                        f"({self._now_ns / NS:.3f} s): ignored (logged once; is an old run still publishing?)")
                return
        lin, ang = msg.twist.linear, msg.twist.angular
        setpoint = Setpoint(lin.x, lin.y, lin.z, ang.z)
        frame = msg.header.frame_id
        if frame == v.base_link:
            vx, vy = frames.body_to_map_velocity(lin.x, lin.y, v.state.yaw)
            setpoint = replace(setpoint, vx=vx, vy=vy)
        elif frame not in ("", names.MAP_FRAME):
            v.bad_frame_setpoints += 1
            if _should_log(v.bad_frame_setpoints):
                self.get_logger().error(
                    f"{v.uav_id}: setpoint in frame '{frame}' (expected '{names.MAP_FRAME}' or "
                    f"'{v.base_link}'): flying hover ({v.bad_frame_setpoints} so far)")
            setpoint = HOVER
        setpoint, rejected = sanitize_setpoint(setpoint)
        if rejected:
            v.rejected_setpoints += 1
            if _should_log(v.rejected_setpoints):
                self.get_logger().error(
                    f"{v.uav_id}: non-finite setpoint at t={stamp / NS:.3f} s: flying hover "
                    f"({v.rejected_setpoints} so far)")
        v.held = setpoint
        v.answered_ns = stamp
        v.answered_wall = time.monotonic()

    # ------------------------------------------------------------------ helpers
    def _ground(self, x: float, y: float, z: float = math.inf) -> float:
        """Terrain height under (x, y) (:func:`sim_uav.world.ground_height`)."""
        grid, values = self._terrain
        return ground_height(grid, values, self._block_max, x, y, z)

    def _event(self, event: str, **fields) -> None:
        payload = {"source": "sim_uav", "event": event, "t": self._now_ns / NS, **fields}
        self._events_pub.publish(String(data=json.dumps(payload, sort_keys=True)))

    def phase_means(self) -> dict[str, float]:
        """Mean wall seconds per step in each phase of the loop so far: ``work`` (stepping and
        publishing), ``wait_ack`` (coverage acknowledgements), ``wait_setpoints``."""
        steps = max(self._step, 1)
        return {name: total / steps for name, total in self._phases.items()}

    def counters(self) -> dict:
        """Fault counters per UAV (captures, timeouts, rejected setpoints, ...)."""
        return {v.uav_id: v.counters() for v in self._vehicles}

    def _decay_held(self, v: _Vehicle) -> None:
        """A step without a fresh setpoint: brake towards hover.

        The held setpoint decays with ``setpoint_decay_time``; it is first capped at the
        current velocity, so a vehicle that was still accelerating towards its last
        command does not speed up any further.
        """
        if self._decay <= 0.0:
            v.held = HOVER
            return
        f = math.exp(-(self._dt_ns / NS) / self._decay)
        h, s = v.held, v.state
        hx, hy = h.vx, h.vy
        if math.hypot(hx, hy) > s.horizontal_speed:
            hx, hy = s.vx, s.vy
        hz = h.vz if abs(h.vz) <= abs(s.vz) else s.vz
        v.held = Setpoint(hx * f, hy * f, hz * f, h.yaw_rate * f)

    # ------------------------------------------------------------------ the loop
    def _wait_for_terrain(self) -> None:
        last_log = time.monotonic()
        while self._terrain is None:
            self._waiter.spin_once(0.5)
            if time.monotonic() - last_log > 10.0:
                last_log = time.monotonic()
                self.get_logger().info(f"still waiting for {names.TERRAIN_ELEVATION} (latched RasterField)")

    def _wait_for_area(self) -> None:
        """Images need the people, hence the zones: wait for /search/area (bounded)."""
        deadline = time.monotonic() + self._startup_timeout
        while not self._people_placed and time.monotonic() < deadline:
            self._waiter.spin_once(min(0.5, max(deadline - time.monotonic(), 0.0)))
        if not self._people_placed:
            self.get_logger().warning(f"no usable {names.SEARCH_AREA} within {self._startup_timeout} s: "
                                      "images show no people until it arrives")

    def _initialise_vehicles(self) -> None:
        for v in self._vehicles:
            x, y = v.offset
            ground = self._ground(x, y)
            if not math.isfinite(ground):
                self.get_logger().error(f"{v.uav_id}: no terrain height at the start point ({x}, {y}); using z = 0")
                ground = 0.0
            v.state = VehicleState(x=x, y=y, z=ground + self._start_height, yaw=self._start_yaw, t=0.0)
            v.prev_state = v.state
            self.get_logger().info(f"{v.uav_id} ({v.limits.name}, {v.camera.name}, image every "
                                   f"{v.interval_ns / NS} s) starts at ({x:.1f}, {y:.1f}, {v.state.z:.1f})")

    def _publish_static_tf(self) -> None:
        if self._tf_static_pub is None:
            return
        transforms = []
        odom = TransformStamped()
        odom.header.frame_id = names.MAP_FRAME
        odom.child_frame_id = names.ODOM_FRAME
        odom.transform.rotation.w = 1.0
        transforms.append(odom)
        for v in self._vehicles:
            cam = TransformStamped()
            cam.header.frame_id = v.base_link
            cam.child_frame_id = v.camera_frame
            q = frames.BODY_TO_CAMERA_OPTICAL
            cam.transform.rotation.x, cam.transform.rotation.y = q[0], q[1]
            cam.transform.rotation.z, cam.transform.rotation.w = q[2], q[3]
            transforms.append(cam)
        self._tf_static_pub.publish(TFMessage(transforms=transforms))

    def _wait_for_peers(self) -> None:
        """Give the controllers (and the coverage node) a chance to be discovered, so that
        neither step 0 nor the first capture is lost."""
        deadline = time.monotonic() + self._startup_timeout
        while True:
            missing = [f"controller of {v.uav_id}" for v in self._vehicles
                       if v.setpoint_sub.get_publisher_count() == 0 or v.odom_pub.get_subscription_count() == 0]
            if self._wait_ack and self._status_sub.get_publisher_count() == 0:
                missing.append(f"coverage node ({names.SEARCH_STATUS} publisher)")
            if self._images and self._image_reader:
                missing += [f"{self._image_reader} of {v.uav_id}" for v in self._vehicles
                            if not any(i.node_name == self._image_reader
                                       for i in self.get_subscriptions_info_by_topic(v.image_pub.topic_name))]
            if self._recorder:
                recorded = [self._clock_pub] + [p for v in self._vehicles for p in (v.odom_pub, v.pose_pub, v.capture_pub)]
                topics = [p.topic_name for p in recorded]
                if self._wait_ack:  # the coverage node may be on another host: its status must be recorded too
                    topics.append(names.SEARCH_STATUS)
                missing += [f"{self._recorder} on {t}" for t in topics
                            if not any(i.node_name == self._recorder for i in self.get_subscriptions_info_by_topic(t))]
            if not missing:
                settle = time.monotonic() + DISCOVERY_SETTLE
                while time.monotonic() < settle:
                    self._waiter.spin_once(settle - time.monotonic())
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(
                    f"starting without {', '.join(missing)}: not discovered within {self._startup_timeout} s")
                return
            self._waiter.spin_once(0.05)

    def _advance(self) -> None:
        dt = self._dt_ns / NS
        t = self._now_ns / NS
        for v in self._vehicles:
            v.prev_state = v.state
            ground = self._ground(v.state.x, v.state.y, v.state.z)
            nxt = step(v.state, v.held, v.limits, dt, self._tau, ground)
            v.state = replace(nxt, t=t)  # time from the integer step count: no drift

    def _publish_captures(self) -> list[_Vehicle]:
        due = []
        for v in self._vehicles:
            for index in due_captures(v.next_capture, v.interval_ns, self._now_ns):
                t_ns = index * v.interval_ns
                v.next_capture = index + 1
                s = interpolate(v.prev_state, v.state, t_ns / NS)
                v.captures_sent += 1
                msg = CameraCapture()
                msg.header.stamp = _ns_to_time(t_ns)
                msg.header.frame_id = names.MAP_FRAME
                msg.uav_id = v.uav_id
                msg.sequence = v.captures_sent
                p = msg.camera_pose
                p.position.x, p.position.y, p.position.z = s.x, s.y, s.z
                q = frames.camera_optical_orientation(s.yaw)
                p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = q
                if self._images:  # the image goes out before its capture event
                    self._publish_image(v, t_ns, (s.x, s.y, s.z), q)
                msg.camera_model = v.camera.name
                msg.horizontal_fov = v.camera.horizontal_fov
                msg.vertical_fov = v.camera.vertical_fov
                # the resolution of the image actually taken: with rendered images that is the
                # downscaled one, so the coverage model's GSD is the one the detector sees
                taken = scaled_spec(v.camera, self._downscale) if self._images else v.camera
                msg.image_width = taken.image_width
                msg.image_height = taken.image_height
                v.capture_pub.publish(msg)
                if v not in due:
                    due.append(v)
        return due

    def _wait_for_acks(self, due: list[_Vehicle]) -> None:
        if self._ground_lost:
            return  # the captures wait in their writers' history; the local lockstep goes on
        deadline = time.monotonic() + self._timeout
        while True:
            missing = [v for v in due if v.images_acked < v.captures_sent]
            if not missing:
                return
            now = time.monotonic()
            # a ground never heard is not lost: across hosts, discovery alone can take seconds
            if self._link_timeout > 0.0 and self._status_wall is not None \
                    and now - self._status_wall >= self._link_timeout:
                self._ground_lost = True
                self._lost_wall, self._lost_ns = now, self._now_ns
                self.get_logger().warning(
                    f"ground link lost at t={self._now_ns / NS:.3f} s: no {names.SEARCH_STATUS} for "
                    f"{now - self._status_wall:.1f} s; going on in lockstep with the onboard controllers, "
                    "the captures are held for the ground")
                self._event("ground_link_lost", unacknowledged={v.uav_id: v.captures_sent - v.images_acked
                                                                for v in self._vehicles})
                return
            remaining = deadline - now
            if remaining <= 0.0:
                for v in missing:
                    v.ack_timeouts += 1
                    if _should_log(v.ack_timeouts):
                        self.get_logger().warning(
                            f"lockstep: coverage node did not acknowledge {v.uav_id}'s image #{v.captures_sent} "
                            f"(status reports {v.images_acked}) within {self._timeout} s at t={self._now_ns / NS:.3f} s "
                            f"(timeout #{v.ack_timeouts}); going on")
                return
            self._waiter.spin_once(min(remaining, 0.25) if self._link_timeout > 0.0 else remaining)

    def _pace_without_ground(self) -> None:
        """While the ground is unreachable, simulated time runs at ``ground_link_loss_real_time_factor``
        times the wall clock (the lockstep alone would run it far faster than a flight)."""
        if not self._ground_lost or self._lost_rtf <= 0.0:
            return
        target = self._lost_wall + (self._now_ns - self._lost_ns) / NS / self._lost_rtf
        while self._ground_lost:
            remaining = target - time.monotonic()
            if remaining <= 0.0:
                return
            self._waiter.spin_once(min(remaining, 0.1))

    def _publish_state(self) -> None:
        stamp = _ns_to_time(self._now_ns)
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        transforms = []
        for v in self._vehicles:
            s = v.state
            px, py, pz = s.x, s.y, s.z
            if self._noise_std > 0.0:
                nx, ny, nz = self._rng.normal(0.0, self._noise_std, 3)
                px, py, pz = px + float(nx), py + float(ny), pz + float(nz)
            qx, qy, qz, qw = frames.yaw_quaternion(s.yaw)
            bvx, bvy = frames.map_to_body_velocity(s.vx, s.vy, s.yaw)

            odom = v.odom_msg
            odom.header.stamp = stamp
            pose = odom.pose.pose
            pose.position.x, pose.position.y, pose.position.z = px, py, pz
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = qx, qy, qz, qw
            tw = odom.twist.twist
            tw.linear.x, tw.linear.y, tw.linear.z = bvx, bvy, s.vz
            tw.angular.z = s.yaw_rate
            v.odom_pub.publish(odom)

            ps = v.pose_msg
            ps.header.stamp = stamp
            ps.pose = pose
            v.pose_pub.publish(ps)

            if self._tf_pub is not None:
                tf = v.tf_msg
                tf.header.stamp = stamp
                tr = tf.transform.translation
                tr.x, tr.y, tr.z = px, py, pz
                tf.transform.rotation = pose.orientation
                transforms.append(tf)
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=transforms))

    def _wait_for_setpoints(self) -> None:
        deadline = time.monotonic() + self._timeout
        while True:
            missing = [v for v in self._vehicles if v.answered_ns != self._now_ns]
            if not missing:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                for v in missing:
                    v.setpoint_timeouts += 1
                    self._decay_held(v)
                    if _should_log(v.setpoint_timeouts):
                        self.get_logger().warning(
                            f"lockstep: no {names.uav_topic(v.uav_id, names.SETPOINT)} stamped "
                            f"{self._now_ns / NS:.3f} s within {self._timeout} s (timeout #{v.setpoint_timeouts}); "
                            f"{v.uav_id} brakes towards hover")
                    if v.setpoint_timeouts == 1:
                        self._event("lockstep_timeout", uav_id=v.uav_id, party="controller")
                return
            self._waiter.spin_once(remaining)

    def _pace(self, wall_start: float) -> None:
        """Free-running mode: keep the real-time factor, take in the latest setpoints."""
        if self._rtf > 0.0:
            target = wall_start + (self._now_ns / NS) / self._rtf
            while True:
                remaining = target - time.monotonic()
                if remaining <= 0.0:
                    break
                self._waiter.spin_once(remaining)
        while self._waiter.drain():
            pass
        now = time.monotonic()
        for v in self._vehicles:
            if now - v.answered_wall > self._timeout:
                self._decay_held(v)

    def run(self) -> None:
        """Simulate until ``max_sim_time`` (or forever); returns on shutdown or the end."""
        self._wait_for_terrain()
        self._initialise_vehicles()
        self._publish_static_tf()
        if self._images:
            self._wait_for_area()
        if self._people_placed:
            self._publish_ground_truth()
        self._wait_for_peers()
        self._event("started", uav_ids=[v.uav_id for v in self._vehicles], dt=self._dt_ns / NS,
                    lockstep=self._lockstep)
        self._publish_state()
        wall_start = wall_log = time.monotonic()
        blocked_start = self._waiter.blocked_time
        cpu_start = time.process_time()
        steps_at_log = 0
        phases = self._phases
        clock = time.perf_counter
        while True:
            # the last state's setpoints are awaited too: they confirm it was delivered
            t0 = clock()
            if self._lockstep:
                self._wait_for_setpoints()
            else:
                self._pace(wall_start)
            t1 = clock()
            phases["wait_setpoints"] += t1 - t0
            if self._max_ns and self._now_ns >= self._max_ns:
                break
            self._pace_without_ground()
            self._step += 1
            self._now_ns = self._step * self._dt_ns
            self._advance()
            due = self._publish_captures()
            if self._walking and self._now_ns >= self._gt_next_ns:
                self._publish_ground_truth()
            t2 = clock()
            if due and self._wait_ack:
                self._wait_for_acks(due)
            t3 = clock()
            self._publish_state()
            phases["work"] += clock() - t3 + t2 - t1
            phases["wait_ack"] += t3 - t2
            if self._step % PHASE_EVENT_STEPS == 0:
                self._event("phases", steps=self._step, wall_s_per_step=self.phase_means())
            now = time.monotonic()
            if now - wall_log >= 30.0:
                rate = (self._step - steps_at_log) / (now - wall_log)
                self.get_logger().info(
                    f"t={self._now_ns / NS:.1f} s, {rate:.0f} steps/s (x{rate * self._dt_ns / NS:.0f} real time), "
                    f"counters {self.counters()}")
                wall_log, steps_at_log = now, self._step
        if not self._lockstep:
            linger = time.monotonic() + 0.2  # let reliable data reach the subscribers before exiting
            while time.monotonic() < linger:
                self._waiter.spin_once(linger - time.monotonic())
        wall = time.monotonic() - wall_start
        busy = wall - (self._waiter.blocked_time - blocked_start)
        cpu = time.process_time() - cpu_start
        steps = max(self._step, 1)
        self.get_logger().info(
            f"max_sim_time reached: {self._step} steps in {wall:.2f} s wall "
            f"({self._step / max(wall, 1e-9):.0f} steps/s, sim's own work {1e6 * busy / steps:.0f} us/step, "
            f"process CPU {1e6 * cpu / steps:.0f} us/step); counters {self.counters()}")
        self._event("finished", steps=self._step, counters=self.counters())

    def request_stop(self) -> None:
        """Stop :meth:`run` from another thread (it returns by ShutdownRequested)."""
        self._waiter.request_stop()

    def close(self) -> None:
        # A reliable sample still in flight (a large image just before the end) is lost for
        # good once its writer is gone: wait, bounded, until every reader acknowledged it.
        if rclpy.ok():
            deadline = time.monotonic() + CLOSE_ACK_TIMEOUT_S
            for publisher in self.publishers:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not publisher.wait_for_all_acked(Duration(seconds=remaining)):
                    break
        self._waiter.close()
        self.destroy_node()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = SimUav()
        node.run()
    except ParameterError as exc:
        print(f"sim_uav: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ShutdownRequested, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise  # a real failure, not a publish racing a shutdown
    finally:
        if node is not None:
            try:
                node.close()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
