"""sim_uav: N simulated multirotors in one process, the graph's lockstep time source.

The world (vehicles, ground, capture schedule, setpoint braking, people) is
:class:`sim_uav.world.SimWorld`; this node wires it to topics. One step of ``dt``
(docs/ARCHITECTURE.md, "Simulated time and lockstep"):

1. advance every vehicle to ``t_k`` with the setpoint it holds;
2. publish the camera captures that fell due in ``(t_{k-1}, t_k]`` (stamps: exact
   multiples of the capture interval, pose interpolated exactly inside the step) and, with
   ``wait_for_coverage_ack``, wait until ``/search/status`` reports ``images >=`` the
   captures sent for that UAV;
3. publish ``/clock = t_k``, then per UAV ``odom``, ``pose`` and one ``/tf`` message;
4. (``lockstep``) wait until every UAV's ``setpoint/velocity`` with ``header.stamp == t_k``
   arrived; older stamps are ignored, newer ones are errors (logged once).

Every wait is bounded by ``lockstep_timeout`` wall seconds; on a timeout the missing
party is logged and counted and the vehicle brakes towards hover
(:meth:`~sim_uav.world.SimWorld.decay_held`). Without ``lockstep`` the sim runs free, paced by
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
  :mod:`sar_common.frames` for the camera axes (image width across track).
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

import json
import sys
import time

import rclpy
from rclpy.duration import Duration
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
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

from sar_common import frames, names
from sar_common.rate_limit import should_log
from sar_common.ros import qos, state_msgs
from sar_common.ros.conversions import polygon_from_msg, take_terrain
from sar_common.ros.params import ParameterError, declare_dataclass
from sim_uav import people as people_model
from sim_uav import world as sim_world
from sim_uav.camera_render import scaled_spec
from sim_uav.fast_wait import ShutdownRequested, SubscriptionWaiter
from sim_uav.lockstep_waits import LockstepWaits
from sim_uav.loop import GroundLink, LoopConfig

try:  # tf2_msgs is part of every ROS install but not of the PyPI wheels
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

NS = sim_world.NS
# After the controllers matched, let discovery finish in the other direction too
# (their setpoint writers matching our readers) so the first setpoint is not lost.
DISCOVERY_SETTLE = 0.5   # [wall s]
# Every this many steps, /mission/events gets the loop's mean wall time per phase ("phases").
PHASE_EVENT_STEPS = 500
CLOSE_ACK_TIMEOUT_S = 3.0  # [wall s] at most, at the end, for readers to acknowledge the last samples


class _Io:
    """One vehicle's topics and reused messages."""

    def __init__(self, node: SimUav, v: sim_world.SimVehicle, images: bool) -> None:
        self.v = v
        self.camera_frame = names.uav_frame(v.uav_id, names.CAMERA_OPTICAL_FRAME)
        topic = lambda relative: names.uav_topic(v.uav_id, relative)  # noqa: E731
        self.odom_pub = node.create_publisher(Odometry, topic(names.ODOMETRY), qos.ODOMETRY)
        self.pose_pub = node.create_publisher(PoseStamped, topic(names.POSE), qos.RELIABLE)
        self.capture_pub = node.create_publisher(CameraCapture, topic(names.CAMERA_CAPTURE), qos.CAPTURES)
        self.image_pub = node.create_publisher(Image, topic(names.CAMERA_IMAGE), qos.RELIABLE) if images else None
        self.info_pub = node.create_publisher(CameraInfo, topic(names.CAMERA_INFO), qos.RELIABLE) if images else None
        self.setpoint_sub = node.create_subscription(TwistStamped, topic(names.SETPOINT),
                                                     lambda msg: node._on_setpoint(self, msg), qos.RELIABLE)
        self.answered_wall = 0.0          # [monotonic s] last accepted setpoint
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
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
        self._lockstep, self._timeout, self._images = world_config.lockstep, c.lockstep_timeout, c.publish_images
        self._wait_ack, self._max_ns = c.wait_for_coverage_ack, c.max_ns
        self._link = GroundLink(c.ground_link_timeout, c.ground_link_loss_real_time_factor)
        self._phases = {"work": 0.0, "wait_ack": 0.0, "wait_setpoints": 0.0}  # [wall s] summed over steps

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
        self._io = [_Io(self, v, self._images) for v in self._world.vehicles]
        self._io_of = {io.v.uav_id: io for io in self._io}
        subs += [io.setpoint_sub for io in self._io]
        self._waiter = SubscriptionWaiter(self, subs)
        self._waits = LockstepWaits(self._world, self._waiter, self._link, self._timeout, self.get_logger(), self._event)
        self._clock_msg = Clock()
        self.get_logger().info(
            f"{len(self._io)} UAV(s) {[io.v.uav_id for io in self._io]}, dt {self._world.dt_ns / NS} s, "
            f"lockstep {self._lockstep} (timeout {self._timeout} s), coverage ack {self._wait_ack}, "
            f"max sim time {self._max_ns / NS or 'unlimited'}; waiting for {names.TERRAIN_ELEVATION}")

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
        counts: dict[str, int] = {}
        for p in placed:
            counts[p.zone] = counts.get(p.zone, 0) + 1
        self.get_logger().info(f"{len(placed)} people placed (seed {self._world.config.people_seed}): {counts}")
        if self._world.has_terrain:
            self._publish_ground_truth()

    def _on_status(self, msg: SearchStatus) -> None:
        if self._link.heard(time.monotonic()):
            self.get_logger().warning(f"ground link restored at t={self._world.now_ns / NS:.3f} s: waiting for the "
                                      "coverage acknowledgements again (the held captures included)")
            self._event("ground_link_restored", captures_sent={v.uav_id: v.captures_sent for v in self._world.vehicles},
                        acknowledged={e.uav_id: int(e.images) for e in msg.uavs})
        for entry in msg.uavs:
            v = self._world.by_id.get(entry.uav_id)
            if v is not None:
                v.images_acked = int(entry.images)

    def _on_setpoint(self, io: _Io, msg: TwistStamped) -> None:
        v, stamp = io.v, state_msgs.time_to_ns(msg.header.stamp)
        lin = msg.twist.linear
        outcome = self._world.accept_setpoint(v, stamp, lin.x, lin.y, lin.z, msg.twist.angular.z, msg.header.frame_id)
        if outcome is sim_world.ACCEPTED:
            io.answered_wall = time.monotonic()
            return
        log = self.get_logger()
        if outcome is sim_world.FUTURE and v.future_setpoints == 1:
            log.error(f"{v.uav_id}: setpoint stamped {stamp / NS:.3f} s is ahead of the sim "
                      f"({self._world.now_ns / NS:.3f} s): ignored (logged once; is an old run still publishing?)")
        if outcome in (sim_world.STALE, sim_world.FUTURE):
            return
        io.answered_wall = time.monotonic()
        if outcome is sim_world.BAD_FRAME and should_log(v.bad_frame_setpoints):
            log.error(f"{v.uav_id}: setpoint in frame '{msg.header.frame_id}' (expected '{names.MAP_FRAME}' or "
                      f"'{v.base_link}'): flying hover ({v.bad_frame_setpoints} so far)")
        elif outcome is sim_world.NON_FINITE and should_log(v.rejected_setpoints):
            log.error(f"{v.uav_id}: non-finite setpoint at t={stamp / NS:.3f} s: flying hover "
                      f"({v.rejected_setpoints} so far)")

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
        io.info_pub.publish(state_msgs.pinhole_camera_info(
            result.spec.image_width, result.spec.image_height, sim_world.camera_intrinsics(result.spec),
            stamp, io.camera_frame))

    def _publish_captures(self, captures: list[sim_world.Capture]) -> list[sim_world.SimVehicle]:
        """The step's captures (each image before its capture); the vehicles that took one."""
        due: list[sim_world.SimVehicle] = []
        for c in captures:
            v, io, s = c.vehicle, self._io_of[c.vehicle.uav_id], c.state
            if self._images:  # the image goes out before its capture event
                self._publish_image(io, c)
            # the resolution of the image actually taken: with rendered images that is the
            # downscaled one, so the coverage model's GSD is the one the detector sees
            taken = scaled_spec(v.camera, self._config.image_downscale) if self._images else v.camera
            io.capture_pub.publish(state_msgs.camera_capture(
                state_msgs.ns_to_time(c.t_ns), v.uav_id, c.sequence, (s.x, s.y, s.z), c.orientation, taken))
            if v not in due:
                due.append(v)
        return due

    def _publish_state(self) -> None:
        stamp = state_msgs.ns_to_time(self._world.now_ns)
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        transforms = []
        position = self._world.odometry_position
        for io in self._io:
            s = io.v.state
            msgs = io.msgs
            msgs.update(stamp, position(s), *frames.heading_body_twist(s.yaw, (s.vx, s.vy, s.vz), s.yaw_rate))
            io.odom_pub.publish(msgs.odometry)
            io.pose_pub.publish(msgs.pose)
            transforms.append(msgs.transform)
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=transforms))

    # ------------------------------------------------------------------ waits
    def _wait_for_startup(self) -> None:
        """The terrain (for ever), with images the people's zones (bounded), then a chance for
        the controllers, the coverage node and any recorder to be discovered, so that
        neither step 0 nor the first capture is lost."""
        last_log = time.monotonic()
        while not self._world.has_terrain:
            self._waiter.spin_once(0.5)
            if time.monotonic() - last_log > 10.0:
                last_log = time.monotonic()
                self.get_logger().info(f"still waiting for {names.TERRAIN_ELEVATION} (latched RasterField)")
        for uav in self._world.start():
            self.get_logger().error(f"{uav}: no terrain height at the start point; using z = 0")
        for v in self._world.vehicles:
            self.get_logger().info(f"{v.uav_id} ({v.limits.name}, {v.camera.name}, image every "
                                   f"{v.interval_ns / NS} s) starts at ({v.state.x:.1f}, {v.state.y:.1f}, "
                                   f"{v.state.z:.1f})")
        self._publish_static_tf()
        deadline = time.monotonic() + self._config.startup_timeout
        while self._images and not self._world.people_placed and time.monotonic() < deadline:
            self._waiter.spin_once(min(0.5, max(deadline - time.monotonic(), 0.0)))
        if self._images and not self._world.people_placed:
            self.get_logger().warning(f"no usable {names.SEARCH_AREA} within {self._config.startup_timeout} s: "
                                      "images show no people until it arrives")
        if self._world.people_placed:
            self._publish_ground_truth()
        deadline = time.monotonic() + self._config.startup_timeout
        while True:
            missing = [f"controller of {io.v.uav_id}" for io in self._io
                       if io.setpoint_sub.get_publisher_count() == 0 or io.odom_pub.get_subscription_count() == 0]
            missing += [f"{reader} on {io.odom_pub.topic_name}" for io in self._io for reader in self._config.odometry_readers
                        if not self._subscribed(reader, io.odom_pub.topic_name)]
            if self._wait_ack and self._status_sub.get_publisher_count() == 0:
                missing.append(f"coverage node ({names.SEARCH_STATUS} publisher)")
            image_reader, recorder = self._config.wait_for_image_subscriber, self._config.wait_for_recorder
            if self._images and image_reader:
                missing += [f"{image_reader} of {io.v.uav_id}" for io in self._io
                            if not self._subscribed(image_reader, io.image_pub.topic_name)]
            if recorder:
                topics = [p.topic_name for p in [self._clock_pub]
                          + [p for io in self._io for p in (io.odom_pub, io.pose_pub, io.capture_pub)]]
                if self._wait_ack:  # the coverage node may be on another host: its status must be recorded too
                    topics.append(names.SEARCH_STATUS)
                missing += [f"{recorder} on {t}" for t in topics if not self._subscribed(recorder, t)]
            if not missing:
                self._waits.spin_until(time.monotonic() + DISCOVERY_SETTLE)
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(
                    f"starting without {', '.join(missing)}: not discovered within {self._config.startup_timeout} s")
                return
            self._waiter.spin_once(0.05)

    def _subscribed(self, node_name: str, topic: str) -> bool:
        return any(i.node_name == node_name for i in self.get_subscriptions_info_by_topic(topic))

    def _pace(self, wall_start: float) -> None:
        """Free-running mode: keep the real-time factor, take in the latest setpoints."""
        rtf = self._config.real_time_factor
        if rtf > 0.0:
            self._waits.spin_until(wall_start + (self._world.now_ns / NS) / rtf)
        while self._waiter.drain():
            pass
        now = time.monotonic()
        for io in self._io:
            if now - io.answered_wall > self._timeout:
                self._world.decay_held(io.v)

    # ------------------------------------------------------------------ the loop
    def phase_means(self) -> dict[str, float]:
        """Mean wall seconds per step in each phase of the loop so far: ``work`` (stepping and
        publishing), ``wait_ack`` (coverage acknowledgements), ``wait_setpoints``."""
        steps = max(self._world.step_count, 1)
        return {name: total / steps for name, total in self._phases.items()}

    def run(self) -> None:
        """Simulate until ``max_sim_time`` (or forever); returns on shutdown or the end."""
        world = self._world
        self._wait_for_startup()
        self._event("started", uav_ids=[v.uav_id for v in world.vehicles], dt=world.dt_ns / NS,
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
                self._waits.wait_for_setpoints()
            else:
                self._pace(wall_start)
            t1 = clock()
            phases["wait_setpoints"] += t1 - t0
            if self._max_ns and world.now_ns >= self._max_ns:
                break
            self._waits.pace_without_ground()
            due = self._publish_captures(world.advance())
            if world.ground_truth_due():
                self._publish_ground_truth()
            t2 = clock()
            if due and self._wait_ack:
                self._waits.wait_for_acks(due)
            t3 = clock()
            self._publish_state()
            phases["work"] += clock() - t3 + t2 - t1
            phases["wait_ack"] += t3 - t2
            if world.step_count % PHASE_EVENT_STEPS == 0:
                self._event("phases", steps=world.step_count, wall_s_per_step=self.phase_means())
            now = time.monotonic()
            if now - wall_log >= 30.0:
                rate = (world.step_count - steps_at_log) / (now - wall_log)
                self.get_logger().info(
                    f"t={world.now_ns / NS:.1f} s, {rate:.0f} steps/s (x{rate * world.dt_ns / NS:.0f} real time), "
                    f"counters {world.counters()}")
                wall_log, steps_at_log = now, world.step_count
        if not self._lockstep:
            self._waits.spin_until(time.monotonic() + 0.2)  # let reliable data reach the subscribers before exiting
        wall = time.monotonic() - wall_start
        busy = wall - (self._waiter.blocked_time - blocked_start)
        cpu = time.process_time() - cpu_start
        steps = max(world.step_count, 1)
        self.get_logger().info(
            f"max_sim_time reached: {world.step_count} steps in {wall:.2f} s wall "
            f"({world.step_count / max(wall, 1e-9):.0f} steps/s, sim's own work {1e6 * busy / steps:.0f} us/step, "
            f"process CPU {1e6 * cpu / steps:.0f} us/step); counters {world.counters()}")
        self._event("finished", steps=world.step_count, counters=world.counters())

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
