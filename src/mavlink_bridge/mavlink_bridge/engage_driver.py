"""Drives the arm / take-off / engage state machine (:class:`mavlink_bridge.engage.EngageSequence`)
against the autopilot session (no rclpy): the session's calls block while the autopilot
answers, so a sequence runs in its own thread and the state machine is ticked under a lock."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

from mavlink_bridge.dialect import Mode
from mavlink_bridge.engage import EngageSequence, Step, VehicleView
from mavlink_bridge.link import mavlink

POLL = 0.02       # [s] between ticks of the sequence while it waits

Log = Callable[[str, str], None]   # (level error | warn | info, text)


def on_ground(telemetry: Any) -> bool:
    """The autopilot's landed state, else (no EXTENDED_SYS_STATE) below 0.5 m above home."""
    t = telemetry
    if t.landed_state:
        return t.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    return t.relative_altitude is not None and t.relative_altitude < 0.5


class EngageDriver:
    """Runs ``sequence`` on ``session``; ``preflight()`` answers the PREFLIGHT step."""

    def __init__(self, sequence: EngageSequence, session: Any, preflight: Callable[[], bool], log: Log) -> None:
        self.sequence = sequence
        self._session = session
        self._preflight = preflight
        self._log = log
        self._lock = threading.Lock()

    def view(self) -> VehicleView:
        s = self._session
        t = s.telemetry()
        return VehicleView(
            link_up=s.link_up, dialect=s.dialect.value if s.dialect else None, armed=t.armed,
            on_ground=on_ground(t), relative_altitude=t.relative_altitude, in_offboard=s.in_offboard,
            want_control=s.want_control, suspended=bool(s.suspended_reason), control_error=bool(s.control_error))

    def trigger(self) -> None:
        """Auto engage (a setpoint was forwarded): start a sequence in a thread if one may start."""
        with self._lock:
            started = self.sequence.trigger(time.monotonic(), self.view())
        if started:
            threading.Thread(target=self.drive, name="mavlink-launch", daemon=True).start()

    def begin_takeoff(self) -> tuple[bool, str]:
        """The operator's take-off: (started, the phase running otherwise)."""
        with self._lock:
            return self.sequence.begin(time.monotonic(), takeoff_only=True), self.sequence.phase.value

    def takeoff(self) -> tuple[bool, str]:
        """The operator's take-off, run to its end (blocking): (success, the service's answer)."""
        started, phase = self.begin_takeoff()
        if not started:
            return False, f"the arm / take-off / engage sequence is running ({phase})"
        ok = self.drive() == "took_off"
        return ok, "took off" if ok else "take-off failed (see log)"

    def abort(self, reason: str) -> None:
        with self._lock:
            self.sequence.abort(reason)
            log = self.sequence.drain_log()
        self._write(log)

    def drive(self) -> str:
        """Run the sequence to its end (blocking); its outcome."""
        while True:
            with self._lock:
                step = self.sequence.tick(time.monotonic(), self.view())
                busy, outcome = self.sequence.busy, self.sequence.outcome
                log = self.sequence.drain_log()
            self._write(log)
            if not busy:
                return outcome
            if step is None:
                time.sleep(POLL)
                continue
            ok, detail = self._run(step)
            with self._lock:
                self.sequence.done(step, time.monotonic(), ok, detail)

    def _run(self, step: Step) -> tuple[bool, str]:
        s = self._session
        if step is Step.PREFLIGHT:
            return self._preflight(), ""
        if step is Step.SET_GUIDED:
            s.set_mode(Mode.OFFBOARD)  # ArduPilot arms and takes off in GUIDED
            return True, ""
        if step is Step.ENGAGE:
            s.engage()
            return True, ""
        result = s.arm() if step is Step.ARM else s.takeoff(self.sequence.config.takeoff_height)
        return result.accepted, result.describe()

    def _write(self, entries: list[tuple[str, str]]) -> None:
        for level, text in entries:
            self._log(level, text)
