"""sim_uav: N simulated multirotors in one process, the graph's lockstep time source.

The world (vehicles, ground, capture schedule, setpoint braking, people) is
:class:`sim_uav.world.SimWorld`, the waits are :class:`sim_uav.lockstep_waits.LockstepWaits`,
the order of a run is :class:`sim_uav.sim_run.SimRun` and the loop's bookkeeping is
:mod:`sim_uav.loop`; this node wires them to topics. The step, the ground link, the topics
and frames it publishes, the setpoints it takes, the images and the people are described in
docs/ARCHITECTURE.md ("Simulated time and lockstep", "sim_uav's topics"). The dynamics never
read the wall clock: with ``lockstep`` a given seed and sequence of setpoints give
bit-identical trajectories.
"""
from __future__ import annotations

import json
import signal
import sys

import rclpy
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
from rosgraph_msgs.msg import Clock
from sar_interfaces.msg import CameraCapture, DetectionArray, RasterField, SearchArea, SearchStatus
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from sar_common import cdr, frames, names
from sar_common.ros import qos, state_msgs
from sar_common.ros.node_main import acknowledge_before_close
from sar_common.ros.conversions import polygon_from_msg, take_message, take_terrain
from sar_common.ros.params import ParameterError, declare_dataclass
from sar_common.threads import single_threaded_blas
from sim_uav import people as people_model
from sim_uav import world as sim_world
from sim_uav.fast_wait import ShutdownRequested, SubscriptionWaiter
from sim_uav.lockstep_waits import LockstepWaits
from sim_uav.loop import GroundLink, LoopConfig, UavEndpoints, config_line, missing_peers, pose_due, pose_period_ns
from sim_uav.sim_run import Outputs, SimRun

try:  # tf2_msgs is part of every ROS install but not of the PyPI wheels
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

NS = sim_world.NS


class _Io:
    """One vehicle's topics and reused messages: camera images if ``images``, the detector's
    answers to them if ``detections`` (the caller's wait for them, which needs images)."""

    def __init__(self, node: SimUav, v: sim_world.SimVehicle, images: bool, detections: bool) -> None:
        self.v = v
        self.camera_frame = names.uav_frame(v.uav_id, names.CAMERA_OPTICAL_FRAME)
        topic = lambda relative: names.uav_topic(v.uav_id, relative)  # noqa: E731
        self.odom_pub = node.create_publisher(Odometry, topic(names.ODOMETRY), qos.ODOMETRY)
        self.pose_pub = node.create_publisher(PoseStamped, topic(names.POSE), qos.POSE)
        self.capture_pub = node.create_publisher(CameraCapture, topic(names.CAMERA_CAPTURE), qos.CAPTURES)
        self.image_pub = node.create_publisher(Image, topic(names.CAMERA_IMAGE), qos.RELIABLE) if images else None
        self.info_pub = node.create_publisher(CameraInfo, topic(names.CAMERA_INFO), qos.RELIABLE) if images else None
        self.setpoint_sub = node.create_subscription(TwistStamped, topic(names.SETPOINT),  # raw: sar_common.cdr
                                                     lambda data: node._on_setpoint(self, data), qos.RELIABLE, raw=True)
        self.detections_sub = node.create_subscription(  # raw: only the stamp of the image answered is read
            DetectionArray, topic(names.DETECTIONS), lambda data: node._on_detections(self, data), qos.RELIABLE,
            raw=True) if detections else None
        self.msgs = state_msgs.StateMessages(v.base_link)


class SimUav(Node):
    """The simulator node; :meth:`run` is its loop.

    It is not spun by an executor: :class:`SubscriptionWaiter` dispatches its subscriptions
    (a lockstep step must cost well under a millisecond), so it offers no parameter or
    type-description services.
    """

    parameter_schemas: tuple[tuple[type, str], ...] = (
        (sim_world.FleetParameters, ""), (sim_world.WorldConfig, ""), (LoopConfig, ""))

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("start_parameter_services", False)
        overrides = list(kwargs.pop("parameter_overrides", None) or [])
        overrides.append(Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False))
        super().__init__("sim_uav", parameter_overrides=overrides, **kwargs)
        fleet = declare_dataclass(self, sim_world.FleetParameters)
        world_config = declare_dataclass(self, sim_world.WorldConfig)
        c = self._config = declare_dataclass(self, LoopConfig)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warning("use_sim_time is true, but sim_uav is the clock source: set it false")
        try:
            self._world = sim_world.SimWorld(fleet.specs(), world_config)
            self._pose_period_ns = pose_period_ns(c.pose_period, self._world.dt_ns)
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
        self._images = c.publish_images
        self._link = GroundLink(c.ground_link_timeout, c.ground_link_loss_real_time_factor)

        self._clock_pub = self.create_publisher(Clock, names.CLOCK, qos.RELIABLE)
        self._events_pub = self.create_publisher(String, names.MISSION_EVENTS, qos.LATCHED)
        self._tf_pub = self._tf_static_pub = None
        if c.publish_tf:
            if TFMessage is None:
                self.get_logger().warning("tf2_msgs is not installed: /tf and /tf_static are not published")
            else:
                self._tf_pub = self.create_publisher(TFMessage, names.TF, qos.RELIABLE)
                self._tf_static_pub = self.create_publisher(TFMessage, names.TF_STATIC, qos.LATCHED)
        self._status_sub = self.create_subscription(SearchStatus, names.SEARCH_STATUS, self._on_status, qos.RELIABLE)
        self._gt_pub = self.create_publisher(PoseArray, names.PEOPLE_GROUND_TRUTH, qos.LATCHED)
        subs = [self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED),
                self._status_sub,
                self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED)]
        self._wait_detections = self._images and c.wait_for_detections
        self._io = [_Io(self, v, self._images, self._wait_detections) for v in self._world.vehicles]
        self._io_of = {io.v.uav_id: io for io in self._io}
        subs += [io.setpoint_sub for io in self._io]
        subs += [io.detections_sub for io in self._io if io.detections_sub is not None]
        self._waiter = SubscriptionWaiter(self, subs)
        self._waits = LockstepWaits(self._world, self._waiter, self._link, c.lockstep_timeout, self.get_logger(),
                                    self._event, self._events_pub.get_subscription_count)
        self._run = SimRun(self._waits, c, Outputs(self._publish_state, self._publish_captures,
                                                   self._publish_ground_truth, self._publish_static_tf))
        self.get_logger().info(config_line(self._world, c))

    # ------------------------------------------------------------------ callbacks
    def _on_terrain(self, msg: RasterField) -> None:
        take_terrain(msg, self._world.set_terrain, self.get_logger())

    def _on_area(self, msg: SearchArea) -> None:
        """Place the people in the zones (once; a re-sent area does not move them)."""
        if self._world.people_placed:
            return
        try:
            placed = self._world.place_people(
                [people_model.ZoneSpec(z.name, polygon_from_msg(z.polygon), float(z.people)) for z in msg.zones])
        except ValueError as exc:
            self.get_logger().error(f"cannot place people in {names.SEARCH_AREA}: {exc}; no people simulated")
            return
        self.get_logger().info(f"{len(placed)} people placed (seed {self._world.config.people_seed}): "
                               f"{people_model.zone_tally(placed)}")
        if self._world.has_terrain:
            self._publish_ground_truth()

    def _on_status(self, msg: SearchStatus) -> None:
        self._waits.status_heard({e.uav_id: int(e.images) for e in msg.uavs})

    def _on_setpoint(self, io: _Io, data: bytes) -> None:
        msg = take_message(data, cdr.TWIST_STAMPED, self.get_logger(), f"{io.v.uav_id}: ignoring setpoint")
        if msg is None:  # no stamp: the step it was meant for waits on
            return
        lin = msg.twist.linear
        self._waits.take_setpoint(io.v, state_msgs.time_to_ns(msg.header.stamp), lin.x, lin.y, lin.z,
                                  msg.twist.angular.z, msg.header.frame_id)

    def _on_detections(self, io: _Io, data: bytes) -> None:
        try:
            stamp_ns = cdr.header_stamp_ns(data)
        except cdr.CdrDecodeError as exc:
            self.get_logger().error(f"{io.v.uav_id}: ignoring detections: {exc}", throttle_duration_sec=5.0)
            return
        self._waits.detection_heard(io.v, stamp_ns)

    # ------------------------------------------------------------------ publishing
    def _event(self, event: str, **fields) -> None:
        payload = {"source": "sim_uav", "event": event, "t": self._world.now_ns / NS, **fields}
        self._events_pub.publish(String(data=json.dumps(payload, sort_keys=True)))

    def _publish_ground_truth(self) -> None:
        """All people at the current sim time, z on the terrain (NaN where there is none)."""
        self._gt_pub.publish(state_msgs.point_poses(self._world.ground_truth().tolist(),
                                                    state_msgs.ns_to_time(self._world.now_ns)))

    def _publish_static_tf(self) -> None:
        if self._tf_static_pub is not None:
            self._tf_static_pub.publish(TFMessage(transforms=[
                state_msgs.static_transform(names.MAP_FRAME, names.ODOM_FRAME)]
                + [state_msgs.static_transform(io.v.base_link, io.camera_frame, frames.BODY_TO_CAMERA_OPTICAL)
                   for io in self._io]))

    def _publish_image(self, io: _Io, capture: sim_world.Capture) -> None:
        """Render the capture's view and publish Image and CameraInfo with its stamp."""
        try:
            result = self._world.render(capture, self._config.image_downscale)
        except ValueError as exc:
            self.get_logger().error(f"{io.v.uav_id}: image at t={capture.t_ns / NS:.3f} s not rendered: {exc}")
            return
        stamp = state_msgs.ns_to_time(capture.t_ns)
        io.image_pub.publish(state_msgs.rgb8_image(result.image, stamp, io.camera_frame))
        io.v.last_image_ns = capture.t_ns
        io.info_pub.publish(state_msgs.pinhole_camera_info(
            result.spec.image_width, result.spec.image_height, sim_world.camera_intrinsics(result.spec),
            stamp, io.camera_frame))

    def _publish_captures(self, captures: list[sim_world.Capture]) -> list[sim_world.SimVehicle]:
        """The step's captures (each image before its capture); the vehicles that took one."""
        due: list[sim_world.SimVehicle] = []
        for c in captures:
            v, io, s = c.vehicle, self._io_of[c.vehicle.uav_id], c.state
            if self._images:  # the image goes out before its capture event
                if self._wait_detections:
                    self._waits.wait_for_detection(v)
                self._publish_image(io, c)
            io.capture_pub.publish(state_msgs.camera_capture(state_msgs.ns_to_time(c.t_ns), v.uav_id, c.sequence,
                                                             (s.x, s.y, s.z), c.orientation,
                                                             self._config.taken_camera(v.camera)))
            if v not in due:
                due.append(v)
        return due

    def _publish_state(self) -> None:
        # /clock and odometry go out every step as bytes packed here (sar_common.cdr): rclpy's
        # conversion of their objects was most of the simulator's own work per step.
        now_ns = self._world.now_ns
        self._clock_pub.publish(cdr.encode_clock(now_ns))
        with_pose = pose_due(now_ns, self._pose_period_ns)
        stamp = state_msgs.ns_to_time(now_ns) if with_pose else None
        transforms = []
        position = self._world.odometry_position
        for io in self._io:
            s = io.v.state
            p = position(s)
            orientation, linear, angular = frames.heading_body_twist(s.yaw, (s.vx, s.vy, s.vz), s.yaw_rate)
            io.odom_pub.publish(cdr.encode_odometry(now_ns, names.MAP_FRAME, io.v.base_link, p, orientation, linear,
                                                    angular))
            if with_pose:
                io.msgs.update(stamp, p, orientation, linear, angular)
                io.pose_pub.publish(io.msgs.pose)
                transforms.append(io.msgs.transform)
        if with_pose and self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=transforms))

    # ------------------------------------------------------------------ waits
    def _missing_peers(self) -> list[str]:
        uavs = [UavEndpoints(io.v.uav_id,
                             io.setpoint_sub.get_publisher_count() > 0 and io.odom_pub.get_subscription_count() > 0,
                             io.odom_pub.topic_name, io.pose_pub.topic_name, io.capture_pub.topic_name,
                             io.image_pub.topic_name if io.image_pub is not None else None,
                             io.detections_sub is None or io.detections_sub.get_publisher_count() > 0)
                for io in self._io]
        return missing_peers(self._config, uavs, self._clock_pub.topic_name, names.SEARCH_STATUS,
                             self._status_sub.get_publisher_count() > 0, self._subscribed)

    def _subscribed(self, node_name: str, topic: str) -> bool:
        return any(i.node_name == node_name for i in self.get_subscriptions_info_by_topic(topic))

    # ------------------------------------------------------------------ the loop
    def phase_means(self) -> dict[str, float]:
        """Mean wall seconds per step in each phase of the loop so far (:class:`sim_uav.loop.PhaseTimes`)."""
        return self._run.phase_means()

    def run(self) -> None:
        """Simulate until ``max_sim_time`` (or forever); returns on shutdown or the end."""
        self._run.startup(self._missing_peers)
        self._run.run()

    def request_stop(self) -> None:
        """Stop :meth:`run` from another thread (it returns by ShutdownRequested)."""
        self._waiter.request_stop()

    def close(self) -> None:
        # A reliable sample still in flight (a large image just before the end) is lost for
        # good once its writer is gone: wait, bounded, until every reader acknowledged it.
        acknowledge_before_close(self)
        self._waiter.close()
        self.destroy_node()


def main(args: list[str] | None = None) -> int:
    single_threaded_blas()  # the render's matrix products: one thread (sar_common.threads)
    # SIGINT / SIGTERM stop the loop (request_stop), not rclpy's handlers: those shut the
    # context down at once, and close() could no longer wait for the last acknowledgements.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    stop_requested = False

    def stop(*_: object) -> None:
        nonlocal stop_requested
        stop_requested = True
        if node is not None:
            node.request_stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)
    code = 0
    try:
        node = SimUav()
        if not stop_requested:
            node.run()
    except ParameterError as exc:
        print(f"sim_uav: {exc}", file=sys.stderr)
        code = 2
    except (ShutdownRequested, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok() and not stop_requested:
            raise  # a real failure, not a publish racing a shutdown
    finally:
        if node is not None:
            try:
                node.close()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
