"""PX4 and ArduPilot copter as the bridge sees them: mode tables, limits, parameter
encoding (no ROS, no I/O).

- modes: PX4 packs ``main << 16 | sub << 24`` into ``custom_mode`` (OFFBOARD is main
  mode 6); ArduPilot copter uses a plain number (GUIDED is 4). :class:`Mode` names the
  role ("offboard" = the mode in which the bridge flies the aircraft) and the tables
  below give each dialect's numbers;
- PX4 accepts OFFBOARD only after it has seen a setpoint stream (> 2 Hz, about 1 s), and
  leaves OFFBOARD (its failsafe) when the stream stops for COM_OF_LOSS_T;
- ArduPilot accepts GUIDED at any time and drops a velocity target after about 3 s
  (GUID_TIMEOUT);
- take-off: PX4 flies MAV_CMD_NAV_TAKEOFF in AUTO.TAKEOFF with an AMSL altitude;
  ArduPilot takes off in GUIDED with an altitude relative to home;
- integer parameters: PX4 sends their bytes in PARAM_VALUE's float field, ArduPilot the
  number as a float.
"""
from __future__ import annotations

import struct
from enum import Enum

from mavlink_bridge.link import mavlink


class Dialect(str, Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Mode(str, Enum):
    """Flight modes by role; each dialect maps them to its own numbers."""

    OFFBOARD = "offboard"    # PX4 OFFBOARD, ArduPilot GUIDED: the bridge flies the aircraft
    HOLD = "hold"            # PX4 AUTO.LOITER, ArduPilot LOITER
    RETURN = "return"        # PX4 AUTO.RTL, ArduPilot RTL
    LAND = "land"            # PX4 AUTO.LAND, ArduPilot LAND
    TAKEOFF = "takeoff"      # PX4 AUTO.TAKEOFF (ArduPilot takes off in GUIDED)
    MISSION = "mission"      # PX4 AUTO.MISSION, ArduPilot AUTO
    POSITION = "position"    # PX4 POSCTL, ArduPilot POSHOLD
    ALTITUDE = "altitude"    # PX4 ALTCTL, ArduPilot ALT_HOLD
    MANUAL = "manual"        # PX4 MANUAL, ArduPilot STABILIZE
    UNKNOWN = "unknown"


# PX4 (main mode, sub mode); px4_custom_mode() packs them as PX4's commander does.
PX4_MODES: dict[Mode, tuple[int, int]] = {
    Mode.MANUAL: (1, 0),
    Mode.ALTITUDE: (2, 0),
    Mode.POSITION: (3, 0),
    Mode.TAKEOFF: (4, 2),
    Mode.HOLD: (4, 3),
    Mode.MISSION: (4, 4),
    Mode.RETURN: (4, 5),
    Mode.LAND: (4, 6),
    Mode.OFFBOARD: (6, 0),
}
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6

# ArduPilot copter custom modes (ArduCopter mode.h).
ARDUPILOT_COPTER_MODES: dict[Mode, int] = {
    Mode.MANUAL: 0,     # STABILIZE
    Mode.ALTITUDE: 2,   # ALT_HOLD
    Mode.MISSION: 3,    # AUTO
    Mode.OFFBOARD: 4,   # GUIDED
    Mode.HOLD: 5,       # LOITER
    Mode.RETURN: 6,     # RTL
    Mode.LAND: 9,       # LAND
    Mode.POSITION: 16,  # POSHOLD
}

# ArduPilot drops a GUIDED velocity target after this long without a new one.
ARDUPILOT_VELOCITY_TIMEOUT = 3.0
# PX4 needs more than 2 Hz as proof of life of the offboard stream.
PX4_MIN_STREAM_RATE = 2.0
# MAV_PARAM_TYPE values that hold integers (PX4 sends them bytewise in the float field).
INT_PARAM_TYPES = {1, 2, 3, 4, 5, 6}


def dialect_of(autopilot: int) -> Dialect | None:
    """The dialect of a HEARTBEAT's MAV_AUTOPILOT (None: neither PX4 nor ArduPilot)."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return Dialect.PX4
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Dialect.ARDUPILOT
    return None


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_decode_mode(custom_mode: int) -> tuple[int, int]:
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_from_custom(dialect: Dialect, custom_mode: int) -> Mode:
    """The role of a HEARTBEAT ``custom_mode`` in a dialect (UNKNOWN if not in the table)."""
    if dialect is Dialect.PX4:
        main, sub = px4_decode_mode(custom_mode)
        for mode, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or m != PX4_MAIN_AUTO):
                return mode
        return Mode.UNKNOWN
    for mode, number in ARDUPILOT_COPTER_MODES.items():
        if number == int(custom_mode):
            return mode
    return Mode.UNKNOWN


def set_mode_params(dialect: Dialect, mode: Mode) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE (param1, param2, param3) for a mode role."""
    custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if dialect is Dialect.PX4:
        if mode not in PX4_MODES:
            raise ValueError(f"PX4 has no mode for {mode.value}")
        main, sub = PX4_MODES[mode]
        return custom, float(main), float(sub)
    if mode not in ARDUPILOT_COPTER_MODES:
        raise ValueError(f"ArduPilot copter has no mode for {mode.value} (it takes off in GUIDED)")
    return custom, float(ARDUPILOT_COPTER_MODES[mode]), 0.0


def px4_int_to_wire(value: int) -> float:
    """An integer parameter as PX4 puts it in the float field: its four bytes."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def px4_int_from_wire(value: float) -> int:
    """The integer in a PX4 PARAM_VALUE float field (see :func:`px4_int_to_wire`)."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def param_to_wire(dialect: Dialect | None, value: float, integer: bool) -> float:
    """PARAM_SET's float field: integers bytewise for PX4, a plain float for ArduPilot."""
    return px4_int_to_wire(int(value)) if integer and dialect is Dialect.PX4 else float(value)


def param_from_wire(dialect: Dialect | None, value: float, param_type: int) -> float:
    """The value of a PARAM_VALUE (PX4's bytewise integers decoded)."""
    if int(param_type) in INT_PARAM_TYPES and dialect is Dialect.PX4:
        return float(px4_int_from_wire(value))
    return float(value)
