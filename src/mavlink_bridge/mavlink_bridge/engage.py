"""The arm / take-off / engage sequence of the bridge as a state machine (no ROS, no I/O).

The node drives it: :meth:`EngageSequence.trigger` on each forwarded setpoint (auto
engage) or :meth:`EngageSequence.begin` for the take-off service, then, while
:attr:`EngageSequence.busy`, :meth:`EngageSequence.tick` with the clock and a
:class:`VehicleView` snapshot. A tick returns the :class:`Step` (a session call) the node
must make now, or None while the sequence waits (climbing, entering OFFBOARD); the node
reports each call's answer with :meth:`EngageSequence.done`. What to log comes out of
:meth:`EngageSequence.drain_log`.

Sequence (auto engage): on the ground with ``auto_takeoff`` off: wait for the operator;
not armed: pre-arm checks, (ArduPilot) GUIDED, arm; on the ground: take off to
``takeoff_height`` and climb to 95 % of it within ``takeoff_timeout``; then engage and wait
for OFFBOARD (``engage_timeout`` + 1 s: the session's own give-up comes first). A denial
or a timeout ends the sequence (counted in :attr:`EngageSequence.failures`, except a failed
pre-arm check, which the node counts); the next setpoint starts it again, at most every
``retry_interval``. The session letting go (override, give-up, recovery policy) ends it
quietly: after that only the operator's engage starts again. :meth:`EngageSequence.abort`
ends it at once (operator commands, shutdown); the answer of a call in flight is then
ignored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from sar_common.parameters import param

CLIMB_FRACTION = 0.95      # take-off done at this fraction of the height
ENGAGE_GRACE = 1.0         # [s] beyond engage_timeout: the session's give-up is reported first


class Step(str, Enum):
    """A call the node makes on the session for the sequence."""

    PREFLIGHT = "preflight"    # the pre-arm checks (the node logs their reasons)
    SET_GUIDED = "set_guided"  # ArduPilot arms and takes off in GUIDED (answer not needed)
    ARM = "arm"
    TAKEOFF = "takeoff"        # to EngageConfig.takeoff_height above home
    ENGAGE = "engage"          # session.engage(): stream and enter OFFBOARD


class Phase(str, Enum):
    IDLE = "idle"
    START = "start"
    PREFLIGHT = "preflight"
    SET_GUIDED = "set_guided"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    ENGAGE = "engage"
    WAIT_OFFBOARD = "wait_offboard"


# the step each calling phase asks for
_STEP_OF = {Phase.PREFLIGHT: Step.PREFLIGHT, Phase.SET_GUIDED: Step.SET_GUIDED, Phase.ARM: Step.ARM,
            Phase.TAKEOFF: Step.TAKEOFF, Phase.ENGAGE: Step.ENGAGE}


@dataclass(frozen=True)
class EngageConfig:
    auto_engage: bool = True         # the node's auto_engage (BridgeConfig)
    auto_takeoff: bool = field(default=True, metadata=param("take off first when on the ground"))
    takeoff_height: float = field(default=20.0, metadata=param(
        "take-off height above home [m]", min_value=1.0, max_value=500.0))
    takeoff_timeout: float = field(default=60.0, metadata=param(  # to reach CLIMB_FRACTION of the height
        "take-off must end within [s]", min_value=1.0, max_value=600.0))
    engage_timeout: float = 10.0     # [s] the session's time to get into OFFBOARD
    retry_interval: float = 5.0      # [s] between automatic starts
    uav: str = "uav"                 # for the log

    def validate(self) -> None:
        for name in ("takeoff_height", "takeoff_timeout", "engage_timeout", "retry_interval"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class VehicleView:
    """What the sequence needs of the session's state, read by the node at each tick."""

    link_up: bool = True
    dialect: str | None = "px4"          # px4 | ardupilot | None (no heartbeat yet)
    armed: bool = False
    on_ground: bool = True
    relative_altitude: float | None = 0.0  # [m] above home
    in_offboard: bool = False
    want_control: bool = False
    suspended: bool = False              # the session let go and waits for the operator
    control_error: bool = False          # the session gave up entering OFFBOARD


class EngageSequence:
    """See the module docstring."""

    def __init__(self, config: EngageConfig) -> None:
        config.validate()
        self.config = config
        self.phase = Phase.IDLE
        self.failures = 0
        self.outcome = ""            # how the last sequence ended: engaged, took_off, failed, ...
        self._takeoff_only = False
        self._on_ground = False
        self._ardupilot = False
        self._last_start = -math.inf
        self._deadline = math.inf
        self._log: list[tuple[str, str]] = []

    @property
    def busy(self) -> bool:
        return self.phase is not Phase.IDLE

    # --- starting and stopping --------------------------------------------------
    def trigger(self, now: float, v: VehicleView) -> bool:
        """Auto engage on a forwarded setpoint: start the sequence if nothing holds it back
        (True: started; the node then drives it)."""
        c = self.config
        if (not c.auto_engage or self.busy or v.want_control or v.suspended or v.control_error
                or not v.link_up or now - self._last_start < c.retry_interval):
            return False  # after a give-up (control_error) only the operator's engage starts again
        self._start(now, takeoff_only=False)
        return True

    def begin(self, now: float, takeoff_only: bool = True) -> bool:
        """The operator's take-off (``takeoff_only``): take off and climb, no engage. False
        while a sequence runs."""
        if self.busy:
            return False
        self._start(now, takeoff_only)
        return True

    def abort(self, reason: str) -> None:
        if self.busy:
            self._finish("aborted", "warn", f"arm / take-off / engage sequence aborted in {self.phase.value}: {reason}")

    def _start(self, now: float, takeoff_only: bool) -> None:
        self._last_start = now
        self._takeoff_only = takeoff_only
        self._deadline = math.inf
        self.outcome = ""
        self.phase = Phase.TAKEOFF if takeoff_only else Phase.START

    def _finish(self, outcome: str, level: str = "", text: str = "", failure: bool = False) -> None:
        self.phase = Phase.IDLE
        self.outcome = outcome
        if failure:
            self.failures += 1
        if text:
            self._log.append((level, text))

    # --- driving ------------------------------------------------------------------
    def tick(self, now: float, v: VehicleView) -> Step | None:
        """The call to make now (None: wait, or the sequence is over: see :attr:`busy`)."""
        c = self.config
        if self.phase is Phase.START:
            if v.dialect is None:
                self._finish("no_dialect")
                return None
            self._on_ground = v.on_ground  # as at the start: the take-off decision holds
            self._ardupilot = v.dialect == "ardupilot"
            if v.on_ground and not c.auto_takeoff:
                self._finish("waiting_for_takeoff", "warn",
                             "on the ground and auto_takeoff is false: waiting (call mavlink/takeoff)")
                return None
            if not v.armed:
                self.phase = Phase.PREFLIGHT
            else:
                self.phase = Phase.TAKEOFF if v.on_ground else Phase.ENGAGE
        if self.phase is Phase.CLIMB:
            if (v.relative_altitude or 0.0) >= CLIMB_FRACTION * c.takeoff_height:
                if self._takeoff_only:
                    self._finish("took_off")
                    return None
                self.phase = Phase.ENGAGE
            elif now > self._deadline:
                self._finish("failed", "error", f"take-off did not reach {CLIMB_FRACTION * c.takeoff_height:.1f} m "
                                                f"in {c.takeoff_timeout} s", failure=True)
                return None
            else:
                return None
        if self.phase is Phase.WAIT_OFFBOARD:
            if v.in_offboard:
                self._finish("engaged", "info", f"in offboard: the stack flies {c.uav}")
            elif v.suspended:
                self._finish("suspended")  # the session said why
            elif now > self._deadline:
                self._finish("failed", "error", "did not get into offboard", failure=True)
            return None
        return _STEP_OF.get(self.phase)

    def done(self, step: Step, now: float, ok: bool, detail: str = "") -> None:
        """The answer to a :class:`Step` (``detail``: the autopilot's, for the log). An answer
        that is not the one the sequence waits for (after an abort) is ignored."""
        if _STEP_OF.get(self.phase) is not step:
            return
        c = self.config
        if step is Step.PREFLIGHT:
            if not ok:
                self._finish("preflight_refused")  # the node logs and counts the reasons
            else:
                self.phase = Phase.SET_GUIDED if self._ardupilot else Phase.ARM
        elif step is Step.SET_GUIDED:
            self.phase = Phase.ARM  # ARM's answer says whether it mattered
        elif step is Step.ARM:
            if not ok:
                self._finish("failed", "error", f"arming failed: {detail}", failure=True)
            else:
                self._log.append(("info", "armed"))
                self.phase = Phase.TAKEOFF if self._on_ground else Phase.ENGAGE
        elif step is Step.TAKEOFF:
            if not ok:
                self._finish("failed", "error", f"take-off failed: {detail}", failure=True)
            else:
                self._log.append(("info", f"taking off to {c.takeoff_height:.1f} m"))
                self._deadline = now + c.takeoff_timeout
                self.phase = Phase.CLIMB
        elif step is Step.ENGAGE:
            self._deadline = now + c.engage_timeout + ENGAGE_GRACE
            self.phase = Phase.WAIT_OFFBOARD

    def drain_log(self) -> list[tuple[str, str]]:
        """(level, text) to log since the last call: level info | warn | error."""
        out, self._log = self._log, []
        return out
