"""A MAVLink session with one autopilot: the bridge's protocol layer, with no ROS in it.

:class:`AutopilotSession` owns a pymavlink connection (UDP, TCP or serial,
:mod:`mavlink_bridge.link`) and runs

- an I/O thread: receives every message, keeps :class:`VehicleTelemetry` current
  (:mod:`mavlink_bridge.telemetry`), matches COMMAND_ACKs, sends our HEARTBEAT, watches
  the autopilot's HEARTBEAT (link loss / recovery), and streams the current setpoint;
- a worker thread for the slow, blocking jobs the I/O thread must not wait on
  (entering OFFBOARD after the warm-up stream, the recovery policy, stream requests).

Dialects (:mod:`mavlink_bridge.dialect`): the session streams at ``setpoint_rate``
(>= 10 Hz) and enters PX4's OFFBOARD after ``offboard_warmup``; it re-sends the current
ArduPilot target at least every ``ardupilot_refresh`` seconds (and at once whenever it
changes), below ArduPilot's GUIDED velocity timeout.

Link loss. The stream stops when the caller's target is older than
``setpoint_timeout`` (the ROS side went silent): the autopilot's own failsafe then takes
over. When the autopilot's heartbeat is missing for ``heartbeat_timeout`` the session
reports it, stops streaming and refuses commands; on recovery it applies
``recovery_policy`` (``hold``, ``return`` or ``resume``). A pilot override is never
fought; OFFBOARD refusals are retried, then given up (:attr:`AutopilotSession.control_error`).
The stream and this control state machine: :mod:`mavlink_bridge.offboard_control`.

Telemetry health: HOME_POSITION is requested until it arrives (each failed request is
reported); a position older than ``position_timeout`` while the heartbeat continues is
reported as stale; TIMESYNC requests go out every ``timesync_period`` and the autopilot's
are answered (:mod:`mavlink_bridge.telemetry_health`).

The session owns its parts the way MAVSDK's ``System`` owns its plugins; each talks to
the autopilot through the session's link (a :class:`~mavlink_bridge.session_types.Channel`)
and is fed by the I/O thread: COMMAND_LONG with retries (:mod:`mavlink_bridge.command_sender`),
parameters (:meth:`AutopilotSession.read_params`, :meth:`AutopilotSession.set_param`,
:mod:`mavlink_bridge.param_client`) and the fence transfer (:meth:`AutopilotSession.upload_fence`,
:meth:`AutopilotSession.download_fence`, :mod:`mavlink_bridge.fence_transfer`). The
configuration and result types are :mod:`mavlink_bridge.session_types`'.

With ``gcs_url`` the session relays between the autopilot and a GCS
(:class:`mavlink_bridge.link.GcsRelay`). With a signing key it signs everything it sends
and rejects every unsigned or wrongly signed packet (:class:`mavlink_bridge.link.SignedLink`),
counted apart (``unsigned_rejected``, ``badsig_rejected``) and reported.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import replace
from typing import Callable

from mavlink_bridge import setpoints
from mavlink_bridge import telemetry as telemetry_mod
from mavlink_bridge.action import Action
from mavlink_bridge.command_sender import CommandSender
from mavlink_bridge.dialect import Dialect, Mode, dialect_of
from mavlink_bridge.event_dispatch import EventDispatcher
from mavlink_bridge.fence_transfer import FenceTransfer
from mavlink_bridge.link import (
    READ_BURST,
    GcsRelay,
    SignedLink,
    mavlink,
    mavutil,
    open_connection,
    signing_counters,
    wait_readable,
)
from mavlink_bridge.link_health import TimeSync
from mavlink_bridge.offboard_control import OffboardControl
from mavlink_bridge.param_client import ParamClient
# The configuration and result types live in session_types; re-exported here, where the
# bridge node, the tests and bench/ import them from.
from mavlink_bridge.session_types import (  # noqa: F401
    Channel,
    CommandResult,
    EventCallback,
    MessageCallback,
    RecoveryPolicy,
    SessionConfig,
)
from mavlink_bridge.telemetry import VehicleTelemetry
from mavlink_bridge.telemetry_health import TelemetryHealth
from sar_common.rate_limit import should_log

__all__ = ["AutopilotSession", "CommandResult", "EventCallback", "MessageCallback", "RecoveryPolicy",
           "SessionConfig"]


class AutopilotSession:
    """One MAVLink link to one autopilot (see the module docstring)."""

    def __init__(
        self,
        connection,
        config: SessionConfig | None = None,
        on_event: EventCallback | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or SessionConfig()
        self.config.validate()
        self._conn = connection
        self._clock = clock
        self._message_callbacks: list[MessageCallback] = []
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._telemetry = VehicleTelemetry()
        self._link_up = False
        self._ever_linked = False
        self._link_up_since: float | None = None
        self._gcs: GcsRelay | None = None
        if self.config.gcs_url:
            self._gcs = GcsRelay(self.config.gcs_url, self.config.source_system, self.config.source_component)
        self._dialect: Dialect | None = (
            None if self.config.dialect == "auto" else Dialect(self.config.dialect)
        )
        self._target_ids: tuple[int, int] | None = None
        if self.config.target_system:
            self._target_ids = (self.config.target_system, self.config.target_component or 0)
        self._t0 = clock()
        self.stats: dict[str, int] = {
            "heartbeats_rx": 0,
            "messages_rx": 0,
            "bad_packets": 0,
            "unsigned_rejected": 0,
            "setpoints_sent": 0,
            "commands_sent": 0,
            "command_retries": 0,
            "command_timeouts": 0,
            "link_losses": 0,
            "link_recoveries": 0,
            "stream_stops": 0,
            "overrides": 0,
            "badsig_rejected": 0,
            "offboard_refusals": 0,
            "offboard_give_ups": 0,
            "home_request_failures": 0,
            "position_stale_episodes": 0,
            "gcs_to_autopilot": 0,
            "autopilot_to_gcs": 0,
        }
        # The parts that talk to the autopilot through this session's link (MAVSDK's plugins).
        cfg = self.config
        channel = Channel(self._send, lambda: self._target_ids, lambda: self._link_up, clock)
        self._commands = CommandSender(channel, self.stats, cfg.source_system,
                                       cfg.command_timeout, cfg.command_retries)
        self._params = ParamClient(channel, lambda: self._dialect, cfg.command_timeout, cfg.command_retries)
        self._fence = FenceTransfer(channel, cfg.source_system, cfg.command_timeout, cfg.command_retries)
        self._jobs: queue.Queue = queue.Queue()
        self._events = EventDispatcher(on_event)  # on_event runs on its own thread
        self._stop = threading.Event()
        self._control = OffboardControl(self, cfg, self.stats, self._lock, channel, self._send_target,
                                        self._event, self._jobs.put, self._stop)
        self._action = Action(self, self._control.release)
        self._health = TelemetryHealth(self, cfg, self.stats, channel, lambda: self._telemetry,
                                       self._event, self._jobs.put)
        self._io_thread = threading.Thread(target=self._io_loop, name="mavlink-io", daemon=True)
        self._worker = threading.Thread(target=self._work_loop, name="mavlink-worker", daemon=True)
        if self.config.signing_key is not None:
            SignedLink(self._conn, self.config.signing_key, self._on_rejected)

    # --- construction, lifetime --------------------------------------------------
    @classmethod
    def open(
        cls,
        url: str,
        config: SessionConfig | None = None,
        on_event: EventCallback | None = None,
        baud: int = 57600,
    ) -> "AutopilotSession":
        config = config or SessionConfig()
        config.validate()
        conn = open_connection(url, config.source_system, config.source_component, baud)
        return cls(conn, config, on_event)

    def start(self) -> "AutopilotSession":
        self._events.thread.start()
        self._io_thread.start()
        self._worker.start()
        return self

    def close(self) -> None:
        """Stop the threads and close the connection (idempotent). The stream stops with
        it: the autopilot's offboard-loss failsafe takes over."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._jobs.put(None)
        self._events.stop()
        for thread in (self._io_thread, self._worker, self._events.thread):
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=2.0)
        try:
            self._conn.close()
        except (OSError, AttributeError):  # pymavlink's TCP link may have no socket left
            pass
        if self._gcs is not None:
            self._gcs.close()

    def __enter__(self) -> "AutopilotSession":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def add_message_callback(self, callback: MessageCallback) -> None:
        """``callback(msg)`` for every message from the autopilot, on the I/O thread
        (keep it short: it delays everything else)."""
        self._message_callbacks.append(callback)

    # --- state -------------------------------------------------------------------
    @property
    def link_up(self) -> bool:
        return self._link_up

    @property
    def dialect(self) -> Dialect | None:
        return self._dialect

    @property
    def want_control(self) -> bool:
        return self._control.want_control

    @property
    def suspended_reason(self) -> str:
        """Why the session let go of the aircraft and waits for :meth:`engage` ('' if not)."""
        return self._control.suspended_reason

    @property
    def streaming(self) -> bool:
        return self._control.streaming

    @property
    def in_offboard(self) -> bool:
        return self._telemetry.mode is Mode.OFFBOARD

    @property
    def control_error(self) -> str:
        """Why the session gave up taking control ('' if it did not): set when the autopilot
        kept refusing OFFBOARD; cleared only by :meth:`engage`."""
        return self._control.control_error

    @property
    def engage_note(self) -> str:
        """What the engagement is waiting for ('' when not engaging or engaged)."""
        return self._control.engage_note

    @property
    def home_known(self) -> bool:
        return self._telemetry.home_time is not None

    @property
    def position_stale(self) -> bool:
        return self._health.position_stale

    def position_age(self) -> float:
        """Seconds since the last GLOBAL_POSITION_INT (since link-up if none yet)."""
        return self._health.position_age(self._clock(), self._link_up_since)

    @property
    def timesync(self) -> TimeSync:
        return self._health.timesync

    def telemetry(self) -> VehicleTelemetry:
        with self._lock:
            return replace(self._telemetry)

    def heartbeat_age(self) -> float:
        t = self._telemetry.heartbeat_time
        return math.inf if t is None else self._clock() - t

    def signing_counters(self) -> dict[str, int]:
        """pymavlink's signing counters (:func:`mavlink_bridge.link.signing_counters`)."""
        return signing_counters(self._conn)

    def wait_for(self, predicate: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
        deadline = self._clock() + timeout
        while self._clock() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return predicate()

    def wait_for_heartbeat(self, timeout: float) -> bool:
        return self.wait_for(lambda: self._link_up, timeout)

    # --- commands ----------------------------------------------------------------
    def command_long(
        self,
        command: int,
        params: tuple[float, ...] | list[float] = (),
        *,
        timeout: float | None = None,
        retries: int | None = None,
    ) -> CommandResult:
        """Send COMMAND_LONG and wait for its COMMAND_ACK (:class:`CommandSender`): resends
        after each ``timeout`` without one, up to ``retries`` times; refused (result None)
        while the autopilot's heartbeat is missing."""
        if threading.current_thread() is self._io_thread:
            raise RuntimeError("command_long would deadlock on the I/O thread")
        return self._commands.command_long(command, params, timeout=timeout, retries=retries)

    # arming, take-off, landing, modes: the action part (mavlink_bridge.action)
    def arm(self, force: bool = False) -> CommandResult:
        return self._action.arm(force)

    def disarm(self, force: bool = False) -> CommandResult:
        return self._action.disarm(force)

    def set_mode(self, mode: Mode) -> CommandResult:
        """Command a mode; once accepted, any mode but OFFBOARD lets go of control."""
        return self._action.set_mode(mode)

    def takeoff(self, height: float) -> CommandResult:
        """Take off to ``height`` metres above home (PX4: AUTO.TAKEOFF with an AMSL
        altitude; ArduPilot: GUIDED then NAV_TAKEOFF relative to home). Arm first."""
        return self._action.takeoff(height)

    def land(self) -> CommandResult:
        return self._action.land()

    def return_to_launch(self) -> CommandResult:
        return self._action.return_to_launch()

    def set_message_interval(self, message_id: int, rate_hz: float) -> CommandResult:
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.command_long(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us), retries=1
        )

    def request_message(self, message_id: int) -> CommandResult:
        return self.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, (message_id,), retries=1)

    # --- parameters (ParamClient) and the autopilot's fence (FenceTransfer) ----------
    def read_params(self, names, timeout: float | None = None, retries: int | None = None) -> dict[str, float | None]:
        """Read parameters with PARAM_REQUEST_READ; None for those not answered. Values
        are fresh: earlier answers are dropped first."""
        return self._params.read_params(names, timeout, retries)

    def set_param(self, name: str, value: float, integer: bool = False) -> float | None:
        """PARAM_SET and wait for the autopilot's PARAM_VALUE; the value it reports (None:
        no answer). Integers go bytewise to PX4, as a plain float to ArduPilot."""
        return self._params.set_param(name, value, integer)

    def upload_fence(self, items, timeout: float | None = None) -> None:
        """Upload fence items (MAV_MISSION_TYPE_FENCE); FenceError on failure."""
        self._fence.upload(items, timeout)

    def download_fence(self, timeout: float | None = None) -> list:
        return self._fence.download(timeout)

    # --- setpoints and control (OffboardControl) -----------------------------------
    def set_velocity_target(self, velocity_ned, yaw_rate_ned: float = 0.0) -> None:
        """The velocity (NED, m/s) and yaw rate (rad/s, positive clockwise seen from above)
        to stream from now on; the stream stops by itself when not refreshed within
        ``setpoint_timeout``."""
        self._control.set_velocity_target(velocity_ned, yaw_rate_ned)

    def set_global_position_target(
        self, lat_e7: int, lon_e7: int, alt_amsl: float,
        velocity_ned=None, yaw_ned: float | None = None,
    ) -> None:
        """A geodetic position target (SET_POSITION_TARGET_GLOBAL_INT, AMSL), optionally
        with a velocity feed-forward and a yaw."""
        self._control.set_global_position_target(lat_e7, lon_e7, alt_amsl, velocity_ned, yaw_ned)

    def clear_target(self) -> None:
        self._control.clear_target()

    def engage(self) -> None:
        """Take control: stream the targets and enter OFFBOARD (GUIDED) once the autopilot
        will accept it. Clears a suspension; returns at once (see :meth:`start_offboard`)."""
        self._control.engage()

    def start_offboard(self, timeout: float | None = None) -> bool:
        """:meth:`engage` and wait until the autopilot reports OFFBOARD."""
        self.engage()
        return self.wait_for(lambda: self.in_offboard, self.config.engage_timeout if timeout is None else timeout)

    def release(self, reason: str = "released") -> None:
        """Stop streaming and leave the aircraft to the autopilot (no mode command)."""
        self._control.release(reason)

    # --- internals: sending --------------------------------------------------------
    def _send(self, fn: Callable) -> None:
        with self._send_lock:
            try:
                fn(self._conn.mav)
            except OSError as exc:
                self._event("warn", f"send failed: {exc}")

    def _boot_ms(self) -> int:
        return int((self._clock() - self._t0) * 1000.0) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        mav_type = (
            mavlink.MAV_TYPE_GCS if self.config.heartbeat_type == "gcs" else mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        )
        self._send(
            lambda mav: mav.heartbeat_send(mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
        )

    def _send_target(self, target: setpoints.Target) -> None:
        ts, tc = self._target_ids
        boot = self._boot_ms()
        self._send(lambda mav: setpoints.send_target(mav, target, boot, ts, tc))
        self.stats["setpoints_sent"] += 1

    # --- internals: link loss and recovery, jobs, events ---------------------------------
    def _on_link_lost(self, now: float) -> None:
        with self._lock:  # link and control state change together
            self._link_up = False
            self._control.on_link_lost()
            self.stats["link_losses"] += 1
        self._control.stream(now)
        self._event(
            "error",
            f"autopilot heartbeat lost ({self.config.heartbeat_timeout:.1f} s): stopped commanding; "
            f"recovery policy '{self.config.recovery_policy}'",
        )
        self._commands.fail_pending()

    def _on_link_recovered(self) -> None:
        self.stats["link_recoveries"] += 1
        self._control.on_link_recovered()

    def _event(self, level: str, text: str) -> None:
        self._events.emit(level, text)

    def _on_rejected(self, kind: str, msg_id: int) -> None:
        """A packet whose signature did not verify (:class:`SignedLink`): counted and
        reported apart, a wrong key is a configuration error or an attack."""
        key = "badsig_rejected" if kind == "badsig" else "unsigned_rejected"
        self.stats[key] += 1
        n = self.stats[key]
        if not should_log(n):
            return
        if kind == "badsig":
            self._event("warn", f"rejected a packet with a wrong signature (message {msg_id}, #{n}): "
                                "the sender has another key, or the packet is forged")
        else:
            self._event("warn", f"rejected an unsigned packet (message {msg_id}, #{n}): signing is on")

    # --- internals: threads --------------------------------------------------------
    def _work_loop(self) -> None:
        while not self._stop.is_set():
            job = self._jobs.get()
            if job is None:
                return
            try:
                job()
            except Exception as exc:  # keep the worker alive; report
                self._event("error", f"worker job failed: {exc!r}")

    def _io_loop(self) -> None:
        next_hb = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + self.config.heartbeat_period
            wait = min(next_hb - now, 0.5 / self.config.setpoint_rate, 0.05)
            wait_readable((self._conn, self._gcs and self._gcs.connection), wait)
            for _ in range(READ_BURST):
                try:
                    msg = self._conn.recv_msg()
                except (OSError, mavutil.mavlink.MAVError) as exc:
                    self.stats["bad_packets"] += 1
                    self._event("warn", f"receive error: {exc}")
                    break
                if msg is None:
                    break
                if self._gcs is not None:
                    self._gcs.to_gcs(msg)
                self._handle(msg)
            if self._gcs is not None:
                self._gcs.from_gcs(self._write_raw)
                self.stats["autopilot_to_gcs"] = self._gcs.to_gcs_count
                self.stats["gcs_to_autopilot"] = self._gcs.to_autopilot_count
            now = self._clock()
            if self._link_up and self._telemetry.heartbeat_time is not None:
                if now - self._telemetry.heartbeat_time > self.config.heartbeat_timeout:
                    self._on_link_lost(now)
            self._health.check(now, self._link_up_since if self._link_up else None)
            self._control.stream(now)
            self._control.poll_engage()

    def _write_raw(self, packet: bytes) -> None:
        with self._send_lock:
            self._conn.write(packet)

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")).lower():  # counted in _on_rejected
                self.stats["bad_packets"] += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        now = self._clock()
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, src, now)
            return
        if self._target_ids is None or src[0] != self._target_ids[0]:
            return
        self.stats["messages_rx"] += 1
        t = self._telemetry
        if mtype == "COMMAND_ACK":
            if not self._commands.on_ack(msg):
                return  # someone else's command
        else:
            with self._lock:
                telemetry_mod.apply(t, telemetry_mod.decode(msg, now, t))
        if mtype == "STATUSTEXT":
            self._event("info", f"autopilot: {msg.text}")
        elif mtype == "PARAM_VALUE":
            self._params.on_param_value(msg)
        elif mtype == "TIMESYNC":
            self._health.on_timesync(msg, now)
        else:
            self._fence.on_message(msg)
        self._notify(msg)

    def _notify(self, msg) -> None:
        """The caller's message callbacks; a failing one is reported, the others still run."""
        for callback in self._message_callbacks:
            try:
                callback(msg)
            except Exception as exc:
                self._event("error", f"message callback failed on {msg.get_type()}: {exc!r}")

    def _on_heartbeat(self, msg, src: tuple[int, int], now: float) -> None:
        if not telemetry_mod.is_autopilot_heartbeat(msg):
            return
        if src == (self.config.source_system, self.config.source_component):
            return
        with self._lock:
            if self._target_ids is None or self._target_ids[1] == 0 and src[0] == self._target_ids[0]:
                self._target_ids = src
                self._event("info", f"autopilot is system {src[0]} component {src[1]}")
            if src != self._target_ids:
                return
            if self._dialect is None:
                self._dialect = dialect_of(msg.autopilot)
                if self._dialect is None:
                    self._event("error", f"autopilot type {msg.autopilot} is neither PX4 nor ArduPilot: set dialect")
                    return
                self._event("info", f"dialect {self._dialect.value}")
            t = self._telemetry
            old_mode = t.mode
            telemetry_mod.apply(t, telemetry_mod.heartbeat(msg, src, self._dialect, now))
            self.stats["heartbeats_rx"] += 1
            left_offboard = self._control.on_mode(t.mode)
            was_up = self._link_up
            self._link_up = True
            if not was_up:
                self._link_up_since = now
            first = not self._ever_linked
            self._ever_linked = True
        if old_mode is not t.mode:
            self._event("info", f"mode {old_mode.value} -> {t.mode.value}")
        if left_offboard:
            self._control.on_left_offboard(t.mode)
        if not was_up:
            if first:
                self._event("info", "autopilot heartbeat received: link up")
                if self.config.request_streams:
                    self._jobs.put(self._health.request_streams)
            else:
                self._on_link_recovered()
        self._notify(msg)
