"""The session's configuration and answers: :class:`SessionConfig` (validated, with the
node's parameter descriptions), :class:`RecoveryPolicy`, :class:`CommandResult` and the
callback types (no ROS). :mod:`mavlink_bridge.session` re-exports them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable

from mavlink_bridge.dialect import ARDUPILOT_VELOCITY_TIMEOUT
from mavlink_bridge.link import check_url, mavlink
from mavlink_bridge.offboard_policy import RetryPolicy
from sar_common.parameters import param


class RecoveryPolicy(str, Enum):
    HOLD = "hold"
    RETURN = "return"
    RESUME = "resume"


@dataclass
class SessionConfig:
    # (parameter descriptions: the node's; the comments say more)
    source_system: int = field(default=1, metadata=param(  # companion computer on the vehicle's system id
        "our MAVLink system id", min_value=1, max_value=255))
    source_component: int = field(default=191, metadata=param(  # MAV_COMP_ID_ONBOARD_COMPUTER
        "our component id (191 onboard computer)", min_value=1, max_value=255))
    heartbeat_type: str = field(default="onboard", metadata=param(  # onboard: MAV_TYPE_ONBOARD_CONTROLLER
        "our HEARTBEAT type", choices=("onboard", "gcs")))
    target_system: int = field(default=0, metadata=param(
        "autopilot system id (0: first heard)", min_value=0, max_value=255))
    target_component: int = field(default=1, metadata=param(
        "autopilot component id (0: first heard)", min_value=0, max_value=255))
    dialect: str = field(default="auto", metadata=param("autopilot dialect", choices=("auto", "px4", "ardupilot")))
    heartbeat_period: float = field(default=1.0, metadata=param(
        "our heartbeat period [s]", min_value=0.05, max_value=5.0))
    heartbeat_timeout: float = field(default=3.0, metadata=param(
        "autopilot lost after [s]", min_value=0.2, max_value=60.0))
    command_timeout: float = field(default=1.0, metadata=param(
        "COMMAND_ACK wait per attempt [s]", min_value=0.05, max_value=30.0))
    command_retries: int = field(default=3, metadata=param(  # extra attempts after the first
        "command re-sends", min_value=0, max_value=20))
    setpoint_rate: float = field(default=20.0, metadata=param(  # PX4 stream rate
        "setpoint stream rate [Hz]", min_value=10.0, max_value=100.0))
    setpoint_timeout: float = field(default=0.5, metadata=param(
        "stop streaming this long after the last ROS setpoint [s]", min_value=0.05, max_value=5.0))
    offboard_warmup: float = field(default=1.0, metadata=param(
        "stream before requesting OFFBOARD [s]", min_value=0.1, max_value=10.0))
    ardupilot_refresh: float = field(default=1.0, metadata=param(  # re-send period of ArduPilot velocity targets
        "ArduPilot target re-send period [s]", min_value=0.05, max_value=2.9))
    engage_timeout: float = field(default=10.0, metadata=param(
        "time to get into OFFBOARD [s]", min_value=1.0, max_value=120.0))
    recovery_policy: str = field(default="hold", metadata=param(
        "after the autopilot link comes back", choices=("hold", "return", "resume")))
    telemetry_rate: float = field(default=20.0, metadata=param(
        "position/attitude rate requested [Hz]", min_value=1.0, max_value=100.0))
    request_streams: bool = field(default=True, metadata=param("SET_MESSAGE_INTERVAL at link-up"))
    signing_key: bytes | None = None       # 32 bytes; None: no signing (from the node's signing_key_file)
    offboard_attempts: int = field(default=5, metadata=param(
        "OFFBOARD requests before giving up", min_value=1, max_value=50))
    offboard_backoff: float = field(default=0.5, metadata=param(  # doubling after each refusal ...
        "wait after the first OFFBOARD refusal [s]", min_value=0.05, max_value=30.0))
    offboard_backoff_max: float = field(default=4.0, metadata=param(  # ... up to this
        "longest wait between requests [s]", min_value=0.05, max_value=60.0))
    position_timeout: float = field(default=1.0, metadata=param(
        "position older than this while heartbeats continue: stale [s]", min_value=0.1, max_value=30.0))
    home_request_period: float = field(default=2.0, metadata=param(
        "re-request HOME_POSITION until it arrives [s]", min_value=0.2, max_value=60.0))
    timesync_period: float = field(default=1.0, metadata=param(  # requests from the autopilot are answered anyway
        "TIMESYNC request period [s] (0: none)", min_value=0.0, max_value=60.0))
    gcs_url: str = field(default="", metadata=param(
        "second MAVLink endpoint forwarding the autopilot to a GCS ('' = none)"))

    def validate(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")

        for name in (
            "heartbeat_period", "heartbeat_timeout", "command_timeout", "setpoint_rate",
            "setpoint_timeout", "offboard_warmup", "ardupilot_refresh", "engage_timeout",
            "telemetry_rate", "offboard_backoff", "offboard_backoff_max", "position_timeout",
            "home_request_period",
        ):
            positive(name)
        if not (math.isfinite(self.timesync_period) and self.timesync_period >= 0):
            raise ValueError(f"timesync_period must be >= 0, got {self.timesync_period!r}")
        self.retry_policy().validate()
        for name in ("source_system", "source_component"):
            if not 1 <= int(getattr(self, name)) <= 255:
                raise ValueError(f"{name} must be in 1..255, got {getattr(self, name)}")
        for name in ("target_system", "target_component"):
            if not 0 <= int(getattr(self, name)) <= 255:
                raise ValueError(f"{name} must be in 0..255, got {getattr(self, name)}")
        if self.command_retries < 0:
            raise ValueError("command_retries must be >= 0")
        if self.setpoint_rate < 10.0:
            raise ValueError(
                f"setpoint_rate {self.setpoint_rate} Hz: PX4 offboard needs a steady stream, use >= 10 Hz"
            )
        if self.heartbeat_timeout <= self.heartbeat_period:
            raise ValueError("heartbeat_timeout must exceed heartbeat_period")
        if self.ardupilot_refresh >= ARDUPILOT_VELOCITY_TIMEOUT:
            raise ValueError(
                f"ardupilot_refresh {self.ardupilot_refresh} s must be below ArduPilot's "
                f"{ARDUPILOT_VELOCITY_TIMEOUT} s velocity timeout"
            )
        if self.dialect not in ("auto", "px4", "ardupilot"):
            raise ValueError(f"dialect {self.dialect!r}: use auto, px4 or ardupilot")
        if self.heartbeat_type not in ("onboard", "gcs"):
            raise ValueError(f"heartbeat_type {self.heartbeat_type!r}: use onboard or gcs")
        RecoveryPolicy(self.recovery_policy)
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("signing_key must be 32 bytes")
        if self.gcs_url:
            check_url(self.gcs_url)

    def retry_policy(self) -> RetryPolicy:
        return RetryPolicy(int(self.offboard_attempts), float(self.offboard_backoff), 2.0,
                           float(self.offboard_backoff_max), float(self.engage_timeout))


@dataclass(frozen=True)
class CommandResult:
    command: int
    result: int | None          # MAV_RESULT, None: no acknowledgement (or not sent)
    attempts: int
    elapsed: float              # [s]
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        name = mavlink.enums["MAV_CMD"].get(self.command)
        cmd = name.name if name is not None else str(self.command)
        if self.result is None:
            return f"{cmd}: {self.reason or 'no acknowledgement'} after {self.attempts} attempt(s)"
        res = mavlink.enums["MAV_RESULT"].get(self.result)
        return f"{cmd}: {res.name if res is not None else self.result} after {self.attempts} attempt(s)"


EventCallback = Callable[[str, str], None]       # (level: info|warn|error, text)
MessageCallback = Callable[[object], None]
SendFunction = Callable[[Callable], None]         # send(lambda mav: mav.xxx_send(...))


@dataclass(frozen=True)
class Channel:
    """What the session's parts (commands, parameters, fence transfer) use of its link:
    ``send`` (under the session's send lock), the autopilot's ids once heard and whether
    its heartbeat is current. Callables, not values: both change on the I/O thread."""
    send: SendFunction
    target: Callable[[], "tuple[int, int] | None"]
    link_up: Callable[[], bool]
    clock: Callable[[], float]

    def peer(self) -> "tuple[int, int] | None":
        """(system, component) of the autopilot while its heartbeat is current, else None:
        nothing is sent to an autopilot that is not heard."""
        target = self.target()
        return target if self.link_up() and target is not None else None
