"""Pre-arm checks of the bridge: what must hold before it arms an aircraft by itself.

Plain Python (no ROS, no I/O): :func:`check` takes what the session and the node know and
returns the reasons to refuse, each a sentence an operator can act on; an empty list
means "arm". The rules:

- the autopilot's home position is known (a HOME_POSITION arrived): take-off heights and
  the autopilot's return point depend on it, and a home computed from the current position
  is a guess;
- GPS: GPS_RAW_INT reports at least a 3D fix; SYS_STATUS says the GPS is present, enabled
  and healthy, and (when the autopilot reports it) that its own pre-arm check passes;
- the geofence is loaded: the bridge's guard has the search area and terrain, and (unless
  disabled) the autopilot holds the same fence, read back and compared;
- the autopilot's own failsafe catches a lost companion computer (read back with
  PARAM_REQUEST_READ, see :func:`failsafe_problems`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from sar_common.parameters import param

# MAV_SYS_STATUS_SENSOR bits (MAVLink common) used here.
SENSOR_GPS = 0x20
SENSOR_PREARM_CHECK = 0x10000000
GPS_FIX_3D = 3

# Parameters read back before arming, per dialect.
PX4_FAILSAFE_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT")
ARDUPILOT_FAILSAFE_PARAMS = ("FS_GCS_ENABLE", "GUID_TIMEOUT", "SYSID_MYGCS")
PX4_FENCE_ACTION = "GF_ACTION"
ARDUPILOT_FENCE_ACTION = "FENCE_ACTION"

# PX4 COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold,
# 6 terminate, 7 disarm. The last two drop the aircraft out of the sky.
PX4_OFFBOARD_LOSS_ACTIONS = {0: "position", 1: "altitude", 2: "manual", 3: "return", 4: "land", 5: "hold"}
# PX4 GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land.
PX4_FENCE_ACTIONS = {2: "hold", 3: "return", 5: "land"}
# ArduCopter FS_GCS_ENABLE: 0 disabled; 1 RTL, 2 RTL/continue in AUTO, 3 SmartRTL or RTL,
# 4 SmartRTL or land, 5 land, 6 DO_LAND_START or RTL, 7 brake or land.
ARDUPILOT_GCS_FAILSAFE = {1, 2, 3, 4, 5, 6, 7}


@dataclass(frozen=True)
class PreflightLimits:
    max_failsafe_delay: float = field(default=5.0, metadata=param(  # COM_OF_LOSS_T / GUID_TIMEOUT
        "longest autopilot offboard/guided loss timeout accepted before arming [s]", min_value=0.1, max_value=60.0))
    ardupilot_refresh: float = 1.0    # [s] the bridge's GUIDED re-send period
    source_system: int = 1            # our system id (ArduPilot's SYSID_MYGCS must name it)
    require_autopilot_fence: bool = True


@dataclass
class PreflightInputs:
    dialect: str                              # "px4" | "ardupilot"
    home_known: bool
    gps_fix_type: int | None                  # GPS_RAW_INT.fix_type; None: never received
    satellites: int = 0
    sensors: tuple[int, int, int] | None = None  # SYS_STATUS present, enabled, health; None: none yet
    guard_ready: bool = False                 # the bridge's geofence and terrain are loaded
    autopilot_fence: str = "disabled"         # "verified" | "disabled" | anything else: why not
    params: dict[str, float | None] = field(default_factory=dict)  # None: not answered


def failsafe_problems(dialect: str, params: dict[str, float | None], limits: PreflightLimits) -> list[str]:
    """Why the autopilot's failsafe parameters would not catch a lost companion computer."""
    out: list[str] = []

    def value(name: str) -> float | None:
        v = params.get(name)
        if v is None or not math.isfinite(v):
            out.append(f"{name} could not be read from the autopilot (PARAM_REQUEST_READ unanswered)")
            return None
        return float(v)

    if dialect == "px4":
        loss_t = value("COM_OF_LOSS_T")
        if loss_t is not None and not 0.0 < loss_t <= limits.max_failsafe_delay:
            out.append(f"COM_OF_LOSS_T = {loss_t:g} s: the offboard-loss failsafe must act within "
                       f"{limits.max_failsafe_delay:g} s of a lost companion (the aircraft flies the last "
                       "setpoint until then)")
        action = value("COM_OBL_RC_ACT")
        if action is not None and int(action) not in PX4_OFFBOARD_LOSS_ACTIONS:
            out.append(f"COM_OBL_RC_ACT = {int(action)}: offboard loss must end in position, altitude, "
                       "manual, return, land or hold (6 terminate / 7 disarm drop the aircraft)")
        if limits.require_autopilot_fence:
            gf = value(PX4_FENCE_ACTION)
            if gf is not None and int(gf) not in PX4_FENCE_ACTIONS:
                out.append(f"{PX4_FENCE_ACTION} = {int(gf)}: a fence breach must make the autopilot hold, "
                           "return or land (0 none / 1 warning catch nothing, 4 terminates)")
    elif dialect == "ardupilot":
        gcs = value("FS_GCS_ENABLE")
        if gcs is not None and int(gcs) not in ARDUPILOT_GCS_FAILSAFE:
            out.append(f"FS_GCS_ENABLE = {int(gcs)}: the GCS failsafe is off, a lost companion is never noticed")
        mygcs = value("SYSID_MYGCS")
        if mygcs is not None and int(mygcs) != limits.source_system:
            out.append(f"SYSID_MYGCS = {int(mygcs)}: the GCS failsafe watches system {int(mygcs)}, not the "
                       f"bridge (system {limits.source_system}): set SYSID_MYGCS = {limits.source_system}")
        timeout = value("GUID_TIMEOUT")
        if timeout is not None:
            if timeout > limits.max_failsafe_delay:
                out.append(f"GUID_TIMEOUT = {timeout:g} s: GUIDED must stop within {limits.max_failsafe_delay:g} s "
                           "of the last target")
            elif timeout <= limits.ardupilot_refresh:
                out.append(f"GUID_TIMEOUT = {timeout:g} s is not above the bridge's re-send period "
                           f"{limits.ardupilot_refresh:g} s: the aircraft would stop between targets")
        if limits.require_autopilot_fence:
            fa = value(ARDUPILOT_FENCE_ACTION)
            if fa is not None and int(fa) == 0:
                out.append(f"{ARDUPILOT_FENCE_ACTION} = 0: a fence breach is only reported")
    else:
        out.append(f"unknown autopilot dialect {dialect!r}")
    return out


def params_to_read(dialect: str, require_autopilot_fence: bool) -> tuple[str, ...]:
    if dialect == "px4":
        return PX4_FAILSAFE_PARAMS + ((PX4_FENCE_ACTION,) if require_autopilot_fence else ())
    return ARDUPILOT_FAILSAFE_PARAMS + ((ARDUPILOT_FENCE_ACTION,) if require_autopilot_fence else ())


def check(inputs: PreflightInputs, limits: PreflightLimits) -> list[str]:
    """Every reason not to arm (empty: all checks pass)."""
    out: list[str] = []
    if not inputs.home_known:
        out.append("home position unknown (no HOME_POSITION from the autopilot yet)")
    if inputs.gps_fix_type is None:
        out.append("no GPS_RAW_INT: GPS fix unknown")
    elif inputs.gps_fix_type < GPS_FIX_3D:
        out.append(f"GPS fix type {inputs.gps_fix_type} ({inputs.satellites} satellites): need a 3D fix")
    if inputs.sensors is None:
        out.append("no SYS_STATUS: sensor health unknown")
    else:
        present, enabled, health = inputs.sensors
        if not (present & SENSOR_GPS and enabled & SENSOR_GPS and health & SENSOR_GPS):
            out.append("SYS_STATUS: GPS not present, enabled and healthy")
        if present & SENSOR_PREARM_CHECK and not health & SENSOR_PREARM_CHECK:
            out.append("SYS_STATUS: the autopilot's own pre-arm checks fail")
    if not inputs.guard_ready:
        out.append("geofence not loaded (no search area and terrain yet)")
    if limits.require_autopilot_fence and inputs.autopilot_fence != "verified":
        out.append(f"autopilot geofence not verified: {inputs.autopilot_fence}")
    out.extend(failsafe_problems(inputs.dialect, inputs.params, limits))
    return out


def run_checks(session: Any, limits: PreflightLimits, guard_ready: bool, fence_state: str) -> list[str]:
    """The pre-arm checks on the autopilot ``session`` (reads its failsafe parameters): the reasons not to arm."""
    s = session
    t = s.telemetry()
    dialect = s.dialect.value if s.dialect else "unknown"
    to_read = params_to_read(dialect, limits.require_autopilot_fence) if s.dialect else ()
    params = s.read_params(to_read) if to_read else {}
    return check(PreflightInputs(
        dialect=dialect, home_known=s.home_known, gps_fix_type=t.gps_fix_type, satellites=t.satellites,
        sensors=t.sensors, guard_ready=guard_ready, autopilot_fence=fence_state, params=params), limits)
