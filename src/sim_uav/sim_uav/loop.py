"""sim_uav's loop settings, the ground link's state and the loop's bookkeeping (pure: no
rclpy, no wall clock read).

:class:`LoopConfig` holds the node's parameters that are not the world's
(:class:`sim_uav.world.WorldConfig`, :class:`sim_uav.world.FleetParameters`): the waits of
the lockstep, the pacing, what is published. :class:`Pace` holds simulated time to
``real_time_factor``; :class:`GroundLink` decides when a silent
coverage node means the ground is unreachable and how fast simulated time runs meanwhile
(docs/ARCHITECTURE.md, "Simulated time and lockstep"); the node passes it wall times.
:func:`missing_peers` names whom the first step still waits for, :func:`setpoint_report`
judges a setpoint's outcome, :class:`PhaseTimes` and :class:`RunStats` sum up the loop,
:func:`config_line` and :func:`start_line` are the startup's log lines.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from sar_common import names
from sar_common.parameters import param
from sar_common.presets import CameraSpec
from sar_common.rate_limit import should_log
from sim_uav import world as sim_world
from sim_uav.camera_render import scaled_spec

NS = sim_world.NS


@dataclass(frozen=True)
class LoopConfig:
    """sim_uav's parameters of its loop (same names)."""

    lockstep_timeout: float = field(default=10.0, metadata=param(
        "longest wait for a setpoint or a coverage acknowledgement [wall s]", min_value=1e-3, max_value=3600.0))
    startup_timeout: float = field(default=30.0, metadata=param(
        "longest wait for the controllers to appear before the first step [wall s]", min_value=0.0, max_value=3600.0))
    real_time_factor: float = field(default=0.0, metadata=param(
        "at most this many times real time (a lockstep no faster, for watching or a test's wall-clock "
        "events); the free-running sim's pace; 0 = as fast as possible", min_value=0.0, max_value=1e6))
    max_sim_time: float = field(default=0.0, metadata=param(
        "stop after this simulated time [s] (0: unlimited)", min_value=0.0, max_value=1e7))
    wait_for_coverage_ack: bool = field(default=True, metadata=param(
        "after each capture wait until /search/status acknowledges it"))
    ground_link_timeout: float = field(default=0.0, metadata=param(
        "wall seconds of /search/status silence, while an acknowledgement is awaited, that mean the ground is "
        "unreachable (then only the local lockstep); 0 = off", min_value=0.0, max_value=600.0))
    ground_link_loss_real_time_factor: float = field(default=1.0, metadata=param(
        "pace of simulated time while the ground is unreachable (a cut of so many wall seconds lasts as long in "
        "flight); 0 = as fast as possible", min_value=0.0, max_value=1000.0))
    ground_link_end_wait: float = field(default=60.0, metadata=param(
        "with ground_link_timeout > 0: wall seconds the simulator waits at the mission's end for the ground to "
        "acknowledge every capture (those held through a link cut), its writers alive; 0 = do not wait",
        min_value=0.0, max_value=3600.0))
    publish_tf: bool = field(default=True, metadata=param("publish /tf and /tf_static"))
    # every delivery costs CPU on the lockstep's critical path (docs/ARCHITECTURE.md): pose and
    # tf serve the readers that need no state between (viewers, the recording, the planner at
    # its epochs, the coverage node's distance); odometry (every step) carries the same state
    pose_period: float = field(default=0.5, metadata=param(
        "publish pose and /tf at every multiple of this many simulated seconds, itself a multiple of dt "
        "(0 = every step); odometry goes out every step", min_value=0.0, max_value=60.0))
    publish_images: bool = field(default=False, metadata=param(
        "render and publish camera/image_raw + camera_info at each capture"))
    image_downscale: float = field(default=8.0, metadata=param(
        "rendered resolution = camera preset's / this (same FOV, GSD x this)", min_value=1.0, max_value=256.0))
    # a detector in the loop runs in wall time: without this wait a fast simulation outruns
    # it and its queue drops images, so what it finds depends on the machine's speed
    wait_for_detections: bool = field(default=False, metadata=param(
        "with images, before a UAV's next image wait (lockstep_timeout) until its detector answered the last one "
        "on <uav>/detections (then it sees every image, on a machine of any speed)"))
    wait_for_image_subscriber: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for a node of this name to subscribe to every UAV's images "
        "('' = do not wait)"))
    wait_for_recorder: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for a node of this name to subscribe to the clock and every "
        "UAV's odometry, pose and captures, so that a recording starts with step 0 ('' = do not wait)"))
    # the odometry of a step is volatile: a lockstep reader matched after step 0 would miss it
    # and the lockstep would time out, so the first step waits for each of these nodes
    wait_for_odometry_readers: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for nodes of these names (comma separated, e.g. the planner "
        "and the controller) to subscribe to every UAV's odometry ('' = only for some subscriber)"))
    wait_for_pose_readers: str = field(default="", metadata=param(
        "the same for every UAV's pose (comma separated, e.g. the planner, whose epochs are poses; '' = none)"))

    @property
    def max_ns(self) -> int:
        """``max_sim_time`` in integer nanoseconds (0: unlimited)."""
        return int(round(self.max_sim_time * NS))

    def taken_camera(self, camera: CameraSpec) -> CameraSpec:
        """The camera of the image actually taken: with rendered images the downscaled one, so
        the coverage model's GSD is the one the detector sees."""
        return scaled_spec(camera, self.image_downscale) if self.publish_images else camera

    @property
    def odometry_readers(self) -> list[str]:
        return _names(self.wait_for_odometry_readers)

    @property
    def pose_readers(self) -> list[str]:
        return _names(self.wait_for_pose_readers)


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def pose_period_ns(pose_period: float, dt_ns: int) -> int:
    """``pose_period`` in ns (0: every step); ValueError unless it is a multiple of the step,
    so that every multiple of it is a step (where the planner's epochs find their pose)."""
    period_ns = int(round(pose_period * NS))
    if period_ns % dt_ns:
        raise ValueError(f"pose_period {pose_period:g} s must be a multiple of dt {dt_ns / NS:g} s (or 0)")
    return period_ns


def pose_due(now_ns: int, period_ns: int) -> bool:
    """Whether pose and tf go out at ``now_ns``: at the multiples of the period (so at t = 0
    and at every planning epoch that is a multiple of it), every step for 0."""
    return period_ns <= 0 or now_ns % period_ns == 0


class Pace:
    """Simulated time at most ``factor`` times the wall clock (0: no limit; ``real_time_factor``).

    Short stretches slower than the pace are made up (the rate holds on average), but a stall
    longer than ``catch_up_s`` wall seconds (a lockstep timeout, a link cut paced at its own
    rate) is not: the pace starts again from it instead of bursting to catch up.
    """

    def __init__(self, factor: float, catch_up_s: float = 1.0, anchor: tuple[float, int] | None = None) -> None:
        self.factor, self.catch_up_s = float(factor), float(catch_up_s)
        self._anchor = anchor  # (wall s, sim ns) the pace counts from; None: the first ask

    def wall_target(self, wall: float, now_ns: int) -> float | None:
        """The wall time simulated time ``now_ns`` may be reached at, asked at ``wall``; None: no limit."""
        if self.factor <= 0.0:
            return None
        if self._anchor is None:
            self._anchor = (wall, now_ns)
        target = self._anchor[0] + (now_ns - self._anchor[1]) / NS / self.factor
        if target < wall - self.catch_up_s:
            self._anchor = (wall, now_ns)
            return wall
        return target


class GroundLink:
    """Whether the ground (the coverage node's ``/search/status``) is reachable.

    Lost: an acknowledgement is awaited while the status, heard before, has been silent for
    ``timeout`` wall seconds (0: never lost; a ground never heard is not lost, since across
    hosts discovery alone can take seconds). Restored: the first status heard again.
    """

    def __init__(self, timeout: float, loss_real_time_factor: float) -> None:
        self.timeout = timeout
        self.loss_rtf = loss_real_time_factor
        self.lost = False
        self.status_wall: float | None = None  # [wall s] last status; None: not heard yet
        self._pace: Pace | None = None  # while lost: from the moment it was lost

    def heard(self, wall: float) -> bool:
        """A status came at ``wall``; whether that restored a lost link."""
        self.status_wall = wall
        restored, self.lost = self.lost, False
        return restored

    def silence(self, wall: float) -> float:
        """Wall seconds since the last status (inf if never heard)."""
        return float("inf") if self.status_wall is None else wall - self.status_wall

    def check_lost(self, wall: float, now_ns: int) -> bool:
        """While an acknowledgement is awaited at ``wall`` (sim time ``now_ns``): whether the
        link is lost now (it then stays lost until :meth:`heard`)."""
        if self.timeout > 0.0 and self.status_wall is not None and wall - self.status_wall >= self.timeout:
            self.lost = True
            # a cut of so many wall seconds lasts as long in flight: a stall during it is made up
            self._pace = Pace(self.loss_rtf, catch_up_s=math.inf, anchor=(wall, now_ns))
            return True
        return False

    def pace_target(self, wall: float, now_ns: int) -> float | None:
        """While lost, asked at ``wall``: the wall time simulated time ``now_ns`` may be reached
        at (``ground_link_loss_real_time_factor`` from the loss on, :class:`Pace`); None when
        not paced."""
        if not self.lost or self._pace is None:
            return None
        return self._pace.wall_target(wall, now_ns)


@dataclass(frozen=True)
class UavEndpoints:
    """What the startup wait checks for one UAV: its topics and whether its controller matched
    (a setpoint writer and an odometry reader)."""

    uav_id: str
    controller_matched: bool
    odom_topic: str
    pose_topic: str
    capture_topic: str
    image_topic: str | None  # None: images off
    detector_matched: bool = True  # a detections writer matched (wait_for_detections)


def missing_peers(config: LoopConfig, uavs: list[UavEndpoints], clock_topic: str, status_topic: str,
                  coverage_matched: bool, subscribed: Callable[[str, str], bool]) -> list[str]:
    """The parties the first step still waits for (empty: start), as the warning names them.

    ``subscribed(node_name, topic)``: whether a node of that name reads ``topic``. With the
    coverage acknowledgement on, the coverage node may be on another host: the recorder must
    then record its status too.
    """
    missing = [f"controller of {u.uav_id}" for u in uavs if not u.controller_matched]
    missing += [f"{reader} on {u.odom_topic}" for u in uavs for reader in config.odometry_readers
                if not subscribed(reader, u.odom_topic)]
    missing += [f"{reader} on {u.pose_topic}" for u in uavs for reader in config.pose_readers
                if not subscribed(reader, u.pose_topic)]
    if config.wait_for_coverage_ack and not coverage_matched:
        missing.append(f"coverage node ({status_topic} publisher)")
    image_reader, recorder = config.wait_for_image_subscriber, config.wait_for_recorder
    if config.publish_images and image_reader:
        missing += [f"{image_reader} of {u.uav_id}" for u in uavs
                    if u.image_topic is not None and not subscribed(image_reader, u.image_topic)]
    if config.publish_images and config.wait_for_detections:  # its first answer must not be lost
        missing += [f"detections publisher of {u.uav_id}" for u in uavs if not u.detector_matched]
    if recorder:
        topics = [clock_topic] + [t for u in uavs for t in (u.odom_topic, u.pose_topic, u.capture_topic)]
        if config.wait_for_coverage_ack:
            topics.append(status_topic)
        missing += [f"{recorder} on {t}" for t in topics if not subscribed(recorder, t)]
    return missing


class PhaseTimes:
    """Wall seconds the loop spent in each phase, summed over the steps: ``work`` (stepping
    and publishing), ``wait_ack`` (coverage acknowledgements), ``wait_setpoints``,
    ``wait_detections`` (the detectors' answers to the last images, ``wait_for_detections``)."""

    def __init__(self) -> None:
        self.totals = {"work": 0.0, "wait_ack": 0.0, "wait_setpoints": 0.0, "wait_detections": 0.0}

    def add(self, wait_setpoints: float, work: float, wait_ack: float, wait_detections: float = 0.0) -> None:
        t = self.totals
        t["wait_setpoints"] += wait_setpoints
        t["work"] += work
        t["wait_ack"] += wait_ack
        t["wait_detections"] += wait_detections

    def means(self, steps: int) -> dict[str, float]:
        """Mean wall seconds per step in each phase over ``steps`` (at least 1)."""
        steps = max(steps, 1)
        return {name: total / steps for name, total in self.totals.items()}


class RunStats:
    """The run's progress and final log lines from wall, blocked-in-wait and CPU seconds the
    node reads (``time.monotonic``, the waiter's ``blocked_time``, ``time.process_time``)."""

    PROGRESS_PERIOD = 30.0  # [wall s] between progress lines

    def __init__(self, wall: float, blocked: float, cpu: float) -> None:
        self.wall_start, self._blocked_start, self._cpu_start = wall, blocked, cpu
        self._wall_log, self._steps_at_log = wall, 0

    def progress(self, wall: float, now_ns: int, dt_ns: int, step_count: int,
                 counters: Callable[[], Mapping[str, Any]]) -> str | None:
        """The progress line when one is due at ``wall`` (then the next is due a period later)."""
        if wall - self._wall_log < self.PROGRESS_PERIOD:
            return None
        rate = (step_count - self._steps_at_log) / (wall - self._wall_log)
        self._wall_log, self._steps_at_log = wall, step_count
        return (f"t={now_ns / NS:.1f} s, {rate:.0f} steps/s (x{rate * dt_ns / NS:.0f} real time), "
                f"counters {counters()}")

    def summary(self, wall: float, blocked: float, cpu: float, step_count: int,
                counters: Mapping[str, Any]) -> str:
        """The last log line (tests parse its ``counters {...}``); ``busy`` is the wall time
        not blocked in waits."""
        wall -= self.wall_start
        busy = wall - (blocked - self._blocked_start)
        cpu -= self._cpu_start
        steps = max(step_count, 1)
        return (f"max_sim_time reached: {step_count} steps in {wall:.2f} s wall "
                f"({step_count / max(wall, 1e-9):.0f} steps/s, sim's own work {1e6 * busy / steps:.0f} us/step, "
                f"process CPU {1e6 * cpu / steps:.0f} us/step); counters {counters}")


def setpoint_report(outcome: str, v: sim_world.SimVehicle, stamp_ns: int, now_ns: int,
                    frame_id: str) -> tuple[bool, str | None]:
    """For a setpoint :meth:`~sim_uav.world.SimWorld.accept_setpoint` judged ``outcome``:
    whether it answers the controller's turn (what is flown, hover included), and the error
    to log (rate-limited; the first future one only; None: nothing)."""
    if outcome is sim_world.ACCEPTED or outcome is sim_world.STALE:
        return outcome is sim_world.ACCEPTED, None
    if outcome is sim_world.FUTURE:
        return False, (f"{v.uav_id}: setpoint stamped {stamp_ns / NS:.3f} s is ahead of the sim "
                       f"({now_ns / NS:.3f} s): ignored (logged once; is an old run still publishing?)"
                       if v.future_setpoints == 1 else None)
    if outcome is sim_world.BAD_FRAME and should_log(v.bad_frame_setpoints):
        return True, (f"{v.uav_id}: setpoint in frame '{frame_id}' (expected '{names.MAP_FRAME}' or "
                      f"'{v.base_link}'): flying hover ({v.bad_frame_setpoints} so far)")
    if outcome is sim_world.NON_FINITE and should_log(v.rejected_setpoints):
        return True, (f"{v.uav_id}: non-finite setpoint at t={stamp_ns / NS:.3f} s: flying hover "
                      f"({v.rejected_setpoints} so far)")
    return True, None


def config_line(world: sim_world.SimWorld, config: LoopConfig) -> str:
    """The node's first log line: the fleet and how it will step."""
    return (f"{len(world.vehicles)} UAV(s) {[v.uav_id for v in world.vehicles]}, dt {world.dt_ns / NS} s, "
            f"lockstep {world.config.lockstep} (timeout {config.lockstep_timeout} s), "
            f"coverage ack {config.wait_for_coverage_ack}, max sim time {config.max_ns / NS or 'unlimited'}; "
            f"waiting for {names.TERRAIN_ELEVATION}")


def start_line(v: sim_world.SimVehicle) -> str:
    """The log line of where (and as what) a vehicle starts."""
    return (f"{v.uav_id} ({v.limits.name}, {v.camera.name}, image every {v.interval_ns / NS} s) starts at "
            f"({v.state.x:.1f}, {v.state.y:.1f}, {v.state.z:.1f})")
