"""The setpoint stream and the offboard control state machine of a session (no ROS):
MAVSDK's offboard plugin. :class:`mavlink_bridge.session.AutopilotSession` owns one and
drives it from its I/O thread (the stream, link loss and recovery, mode changes) and its
worker thread (entering OFFBOARD).

Stream. The current target goes out at ``setpoint_rate`` (:mod:`mavlink_bridge.setpoints`)
while control is wanted, the link is up and the target is fresher than
``setpoint_timeout``; a silent ROS side stops it and the autopilot's own failsafe takes
over. A new target goes out at once; an unchanged ArduPilot target is re-sent every
``ardupilot_refresh`` (below its GUIDED velocity timeout). PX4's OFFBOARD is requested
after ``offboard_warmup`` of stream.

Link loss and recovery: control is dropped on loss unless ``recovery_policy`` is
``resume``; on recovery ``hold`` / ``return`` command that mode and wait for the operator,
``resume`` streams again and re-enters OFFBOARD. A mode change away from OFFBOARD while
the stream was healthy is a pilot (or autopilot) override: let go and never fight it.

OFFBOARD refused: each refusal is retried after a back-off (``offboard_attempts``,
``offboard_backoff`` doubling up to ``offboard_backoff_max``, all within
``engage_timeout``); then it gives up: lets go, reports the autopilot's last answer as
:attr:`OffboardControl.control_error` and does not engage again until :meth:`engage`
(:mod:`mavlink_bridge.offboard_policy`).

Its state is guarded by the session's lock (shared: the session changes the link state
and the control state together under it).
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable, Protocol

from mavlink_bridge import setpoints
from mavlink_bridge.dialect import Dialect, Mode, set_mode_params
from mavlink_bridge.link import mavlink
from mavlink_bridge.offboard_policy import OffboardAttempts
from mavlink_bridge.session_types import Channel, CommandResult, EventCallback, RecoveryPolicy, SessionConfig


class ControlHost(Protocol):
    """What the control uses of its session (the public API)."""

    @property
    def dialect(self) -> Dialect | None: ...

    @property
    def in_offboard(self) -> bool: ...

    def command_long(self, command: int, params: tuple[float, ...] | list[float] = (), *,
                     timeout: float | None = None, retries: int | None = None) -> CommandResult: ...

    def wait_for(self, predicate: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool: ...


class OffboardControl:
    """Streams the targets and takes / lets go of control (see the module docstring).
    ``send_target(target)`` sends one, ``event(level, text)`` reports, ``submit(job)``
    runs a blocking job on the session's worker thread, ``stop`` is set at close."""

    def __init__(self, host: ControlHost, config: SessionConfig, stats: dict[str, int],
                 lock: threading.RLock, channel: Channel, send_target: Callable[[setpoints.Target], None],
                 event: EventCallback, submit: Callable[[Callable[[], None]], None],
                 stop: threading.Event) -> None:
        self._host = host
        self.config = config
        self.stats = stats
        self._lock = lock
        self._channel = channel
        self._clock = channel.clock
        self._send_target = send_target
        self._event = event
        self._submit = submit
        self._stop = stop
        self._target: setpoints.Target | None = None
        self._target_seq = 0
        self._sent_seq = -1
        self._stream_since: float | None = None
        self._last_stream_send = -math.inf
        self._want_control = False
        self._engaging = False
        self._last_engage_try = -math.inf
        self._offboard_seen = False
        self._suspended_reason = ""
        self._control_at_loss = False
        self._stream_stopped_at: float | None = None
        self._attempts = OffboardAttempts(self.config.retry_policy())
        self._control_error = ""
        self._engage_note = ""

    # --- state -------------------------------------------------------------------------
    @property
    def want_control(self) -> bool:
        return self._want_control

    @property
    def suspended_reason(self) -> str:
        return self._suspended_reason

    @property
    def streaming(self) -> bool:
        return self._stream_since is not None

    @property
    def control_error(self) -> str:
        return self._control_error

    @property
    def engage_note(self) -> str:
        return self._engage_note if self._want_control and not self._host.in_offboard else ""

    # --- the caller's side ---------------------------------------------------------------
    def set_velocity_target(self, velocity_ned, yaw_rate_ned: float = 0.0) -> None:
        with self._lock:
            target = setpoints.velocity_target(velocity_ned, yaw_rate_ned, self._clock(), self._target_seq + 1)
            self._target_seq, self._target = target.seq, target
        self.stream(self._clock())  # send at once: no stream-period latency

    def set_global_position_target(
        self, lat_e7: int, lon_e7: int, alt_amsl: float,
        velocity_ned=None, yaw_ned: float | None = None,
    ) -> None:
        with self._lock:
            target = setpoints.global_target(lat_e7, lon_e7, alt_amsl, velocity_ned, yaw_ned,
                                             self._clock(), self._target_seq + 1)
            self._target_seq, self._target = target.seq, target
        self.stream(self._clock())

    def clear_target(self) -> None:
        with self._lock:
            self._target = None

    def engage(self) -> None:
        with self._lock:
            self._want_control = True
            self._suspended_reason = ""
            self._offboard_seen = False
            self._control_error = ""
            self._engage_note = ""
            self._attempts = OffboardAttempts(self.config.retry_policy())
        self._schedule_engage(force=True)

    def release(self, reason: str, suspend: bool = False) -> None:
        """Stop streaming and leave the aircraft to the autopilot; with ``suspend`` wait
        for :meth:`engage` (``reason`` becomes :attr:`suspended_reason`)."""
        with self._lock:
            was = self._want_control
            self._want_control = False
            self._offboard_seen = False
            if suspend:
                self._suspended_reason = reason
        if was:
            self._event("info", f"released control: {reason}")

    # --- the I/O thread's side -------------------------------------------------------------
    def stream(self, now: float) -> None:
        """Send the current target if the stream is on and it is due."""
        with self._lock:
            target = self._target
            fresh = target is not None and now - target.stamp <= self.config.setpoint_timeout
            link_up = self._channel.link_up()
            active = fresh and self._want_control and link_up and self._channel.target() is not None
            if not active:
                if self._stream_since is not None:
                    self._stream_since = None
                    self._stream_stopped_at = now
                    if not fresh and self._want_control and link_up:
                        self.stats["stream_stops"] += 1
                        self._event(
                            "warn",
                            f"no setpoint for {self.config.setpoint_timeout:.2f} s: streaming stopped, "
                            "the autopilot's offboard-loss failsafe takes over",
                        )
                return
            period = setpoints.resend_period(self._host.dialect, self.config.setpoint_rate,
                                             self.config.ardupilot_refresh)
            if not setpoints.due(target, self._sent_seq, now, self._last_stream_send, period):
                return
            if self._stream_since is None:
                self._stream_since = now
            self._last_stream_send = now
            self._sent_seq = target.seq
        self._send_target(target)

    def poll_engage(self) -> None:
        """Once a loop: ask for OFFBOARD (again) while control is wanted, the stream runs
        and the autopilot is not in OFFBOARD yet."""
        if (
            self._want_control and self._channel.link_up() and not self._engaging and not self._offboard_seen
            and not self._host.in_offboard and self._stream_since is not None
        ):
            self._schedule_engage()

    def on_mode(self, mode: Mode) -> bool:
        """The autopilot's mode from a heartbeat (under the session's lock); True when it
        left OFFBOARD while we fly (then call :meth:`on_left_offboard` outside the lock)."""
        left_offboard = self._want_control and self._offboard_seen and mode is not Mode.OFFBOARD
        if mode is Mode.OFFBOARD and self._want_control:
            self._offboard_seen = True
        return left_offboard

    def on_left_offboard(self, new_mode: Mode) -> None:
        """The autopilot left OFFBOARD while we fly. With the stream running that is a
        pilot (or autopilot) override: let go and never fight it. With the stream stopped
        (ROS silent, or the link was down) it is the autopilot's failsafe: resume later if
        the policy says so, otherwise let go and wait for the operator.

        A target older than ``setpoint_timeout`` means the stream had stopped, even if the
        I/O thread (starved on a busy machine) has not yet said so: the autopilot's failsafe
        can then come first, and it is still the failsafe, not an override."""
        now = self._clock()
        with self._lock:
            target = self._target
            stale = target is None or now - target.stamp > self.config.setpoint_timeout
        if stale:
            self.stream(now)  # what the I/O thread would have found: the stream stopped
        failsafe = self._stream_since is None
        policy = RecoveryPolicy(self.config.recovery_policy)
        if failsafe and policy is RecoveryPolicy.RESUME:
            with self._lock:
                self._offboard_seen = False
            self._event("warn", f"autopilot failsafe to {new_mode.value}: will re-enter offboard when the stream resumes")
            return
        self.stats["overrides"] += 1
        reason = (
            f"autopilot failsafe to {new_mode.value} after the setpoint stream stopped" if failsafe
            else f"autopilot left offboard for {new_mode.value} while streaming: pilot or autopilot override"
        )
        self.release(reason, suspend=True)

    def on_link_lost(self) -> None:
        """The autopilot's heartbeat is missing (under the session's lock, with the link
        marked down): drop control unless the policy resumes it."""
        with self._lock:
            self._control_at_loss = self._want_control
            policy = RecoveryPolicy(self.config.recovery_policy)
            if self._want_control and policy is not RecoveryPolicy.RESUME:
                self._want_control = False

    def on_link_recovered(self) -> None:
        policy = RecoveryPolicy(self.config.recovery_policy)
        if not self._control_at_loss:
            self._event("info", "autopilot heartbeat back")
            return
        self._event("warn", f"autopilot heartbeat back: applying recovery policy '{policy.value}'")
        if policy is RecoveryPolicy.RESUME:
            with self._lock:
                self._offboard_seen = False
                self._attempts = OffboardAttempts(self.config.retry_policy())
            self._schedule_engage(force=True)
            return
        mode = Mode.HOLD if policy is RecoveryPolicy.HOLD else Mode.RETURN
        with self._lock:
            self._control_at_loss = False
            self._suspended_reason = f"link recovered, policy {policy.value}: waiting for the operator"

        def job() -> None:
            result = self._host.command_long(mavlink.MAV_CMD_DO_SET_MODE, set_mode_params(self._host.dialect, mode))
            level = "info" if result.accepted else "error"
            self._event(level, f"recovery: {mode.value} -> {result.describe()}")

        self._submit(job)

    # --- entering OFFBOARD (the worker thread) ----------------------------------------------
    def _schedule_engage(self, force: bool = False) -> None:
        now = self._clock()
        with self._lock:
            if self._engaging or self._control_error or (not force and now - self._last_engage_try < 1.0):
                return
            self._engaging = True
            self._last_engage_try = now
        self._submit(self._engage_job)

    def _engage_job(self) -> None:
        """Ask for OFFBOARD once the autopilot can accept it; on a refusal wait as the retry
        policy says, and give up when it says so (see offboard_policy)."""
        host = self._host
        try:
            attempts = self._attempts
            waited_since = self._clock()
            while not self._stop.is_set():
                if not self._want_control or host.in_offboard:
                    return
                now = self._clock()
                if attempts.expired(now):
                    self._give_up(attempts)
                    return
                ready = self._channel.link_up() and host.dialect is not None
                if ready and host.dialect is Dialect.PX4:
                    since = self._stream_since
                    ready = since is not None and now - since >= self.config.offboard_warmup
                if not ready:
                    if now - waited_since > self.config.engage_timeout:
                        return  # no stream (or no link): the I/O loop schedules us again
                    self._engage_note = "waiting for the setpoint stream"
                    time.sleep(0.05)
                    continue
                attempts.started(now)
                result = host.command_long(
                    mavlink.MAV_CMD_DO_SET_MODE, set_mode_params(host.dialect, Mode.OFFBOARD)
                )
                if result.accepted:
                    host.wait_for(lambda: host.in_offboard or not self._want_control, 2.0)
                    if host.in_offboard:
                        self._engage_note = ""
                        self._attempts = OffboardAttempts(self.config.retry_policy())
                        self._event("info", f"{host.dialect.value}: in {Mode.OFFBOARD.value} mode")
                        return
                    if not self._want_control:
                        return
                    answer = f"{result.describe()}, but the mode did not change"
                else:
                    answer = result.describe()
                self.stats["offboard_refusals"] += 1
                wait = attempts.refused(self._clock(), answer)
                if wait is None:
                    self._give_up(attempts)
                    return
                self._engage_note = (f"offboard refused {attempts.refusals} time(s) ({answer}); "
                                     f"next request in {wait:.1f} s")
                self._event("warn", f"entering offboard refused ({attempts.refusals} of at most "
                                    f"{attempts.policy.max_attempts}): {answer}; retrying in {wait:.1f} s")
                if self._stop.wait(wait):
                    return
                waited_since = self._clock()
        finally:
            with self._lock:
                self._engaging = False

    def _give_up(self, attempts: OffboardAttempts) -> None:
        reason = f"gave up entering offboard: {attempts.verdict()}"
        with self._lock:
            self._control_error = reason
            self._engage_note = ""
        self.stats["offboard_give_ups"] += 1
        self.release(reason, suspend=True)
        self._event("error", f"{reason}; not engaging again until the operator calls engage")
