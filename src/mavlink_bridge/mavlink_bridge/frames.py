"""Frame conversions between ROS (REP-103/105) and MAVLink, done once, here.

ROS side: ``map`` is ENU (x east, y north, z up), bodies are FLU (x forward, y left,
z up), yaw is 0 east and counter-clockwise positive. MAVLink side: local frames are
NED (x north, y east, z down), bodies are FRD, yaw/heading is 0 north and clockwise
positive. Positions from the autopilot are taken geodetically (GLOBAL_POSITION_INT)
and mapped into ``map`` through the mission's :class:`~sar_common.geodesy.GeoAnchor`,
so the autopilot's own local origin (EKF origin) never has to coincide with ``map``.

``SET_POSITION_TARGET_*`` type masks say which fields the autopilot must *ignore*;
:func:`type_mask` builds them from the fields in use and :func:`fields_in_use` reads
them back (the vehicle simulator uses it, and the tests check both against pymavlink's
constants).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from sar_common.frames import heading_body_twist, rotation_from_quaternion, yaw_quaternion
from sar_common.geodesy import GeoAnchor

# POSITION_TARGET_TYPEMASK bits (MAVLink common.xml); each bit set = field ignored.
IGNORE_X = 1
IGNORE_Y = 2
IGNORE_Z = 4
IGNORE_VX = 8
IGNORE_VY = 16
IGNORE_VZ = 32
IGNORE_AX = 64
IGNORE_AY = 128
IGNORE_AZ = 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

_POSITION_BITS = IGNORE_X | IGNORE_Y | IGNORE_Z
_VELOCITY_BITS = IGNORE_VX | IGNORE_VY | IGNORE_VZ
_ACCEL_BITS = IGNORE_AX | IGNORE_AY | IGNORE_AZ


def type_mask(
    *,
    position: bool = False,
    velocity: bool = False,
    acceleration: bool = False,
    yaw: bool = False,
    yaw_rate: bool = False,
) -> int:
    """Type mask that uses exactly the named field groups (all others ignored)."""
    if yaw and yaw_rate:
        # PX4 and ArduPilot both take one of the two; sending both is ambiguous.
        raise ValueError("a setpoint uses either yaw or yaw_rate, not both")
    if not (position or velocity or acceleration):
        raise ValueError("a setpoint must use position, velocity or acceleration")
    mask = 0
    if not position:
        mask |= _POSITION_BITS
    if not velocity:
        mask |= _VELOCITY_BITS
    if not acceleration:
        mask |= _ACCEL_BITS
    if not yaw:
        mask |= IGNORE_YAW
    if not yaw_rate:
        mask |= IGNORE_YAW_RATE
    return mask


# Velocity + yaw rate: what the controllers send (1479, ArduPilot's documented mask too).
MASK_VELOCITY_YAW_RATE = type_mask(velocity=True, yaw_rate=True)
# Position + velocity feed-forward + yaw rate (1472).
MASK_POSITION_VELOCITY_YAW_RATE = type_mask(position=True, velocity=True, yaw_rate=True)
# Position + velocity feed-forward, heading left to the autopilot (3520).
MASK_POSITION_VELOCITY = type_mask(position=True, velocity=True)
# Position only with yaw held (2552): hold a point.
MASK_POSITION_YAW = type_mask(position=True, yaw=True)


@dataclass(frozen=True)
class FieldsInUse:
    position: bool
    velocity: bool
    acceleration: bool
    yaw: bool
    yaw_rate: bool


def fields_in_use(mask: int) -> FieldsInUse:
    """Which field groups a received type mask uses. A group counts only if all of its
    axes are used: partial masks (e.g. x/y position with z velocity) are not supported
    by this stack and read as unused."""
    mask = int(mask)
    return FieldsInUse(
        position=(mask & _POSITION_BITS) == 0,
        velocity=(mask & _VELOCITY_BITS) == 0,
        acceleration=(mask & _ACCEL_BITS) == 0,
        yaw=(mask & IGNORE_YAW) == 0,
        yaw_rate=(mask & IGNORE_YAW_RATE) == 0,
    )


# --- vectors -------------------------------------------------------------------
# ENU <-> NED swaps x/y and negates z; the map is its own inverse.
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# FLU <-> FRD negates y and z; also its own inverse.
_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(vector) -> np.ndarray:
    """ENU vector(s) (..., 3) -> NED; positions, velocities and accelerations alike."""
    v = np.asarray(vector, dtype=float)
    if v.shape[-1] != 3:
        raise ValueError(f"expected (..., 3) vectors, got shape {v.shape}")
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(vector) -> np.ndarray:
    """NED vector(s) (..., 3) -> ENU."""
    return enu_to_ned(vector)


def flu_to_frd(vector) -> np.ndarray:
    """Body vector(s) FLU -> FRD (e.g. angular rates)."""
    v = np.asarray(vector, dtype=float)
    if v.shape[-1] != 3:
        raise ValueError(f"expected (..., 3) vectors, got shape {v.shape}")
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def frd_to_flu(vector) -> np.ndarray:
    return flu_to_frd(vector)


# --- yaw -----------------------------------------------------------------------
def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-pi, pi]."""
    return math.remainder(float(angle), 2.0 * math.pi)


def yaw_enu_to_ned(yaw_enu: float) -> float:
    """ENU yaw (0 east, CCW) -> NED yaw (0 north, CW), wrapped to [-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - float(yaw_enu))


def yaw_ned_to_enu(yaw_ned: float) -> float:
    return wrap_pi(math.pi / 2.0 - float(yaw_ned))


def yaw_rate_enu_to_ned(rate: float) -> float:
    """Yaw rates flip sign: CCW about up == CW about down."""
    return -float(rate)


def yaw_rate_ned_to_enu(rate: float) -> float:
    return -float(rate)


def heading_cdeg(yaw_ned: float) -> int:
    """NED yaw [rad] -> GLOBAL_POSITION_INT.hdg [cdeg] in 0..35999."""
    return int(round(math.degrees(yaw_ned) * 100.0)) % 36000


# --- attitude ------------------------------------------------------------------
def _rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _euler_zyx(rot: np.ndarray) -> tuple[float, float, float]:
    pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    roll = math.atan2(rot[2, 1], rot[2, 2])
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    return roll, pitch, yaw


def _quat_from_rot(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
    m = rot
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return x / n, y / n, z / n, w / n


def attitude_ned_to_enu_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """MAVLink ATTITUDE (FRD body in NED, ZYX Euler, rad) -> ROS orientation of the FLU
    body in ENU as a quaternion (x, y, z, w)."""
    rot_enu_flu = _ENU_NED @ _rot_zyx(roll, pitch, yaw) @ _FLU_FRD
    return _quat_from_rot(rot_enu_flu)


def enu_quaternion_to_attitude_ned(q) -> tuple[float, float, float]:
    """ROS orientation (FLU in ENU, quaternion x, y, z, w) -> (roll, pitch, yaw) of the FRD
    body in NED."""
    rot_ned_frd = _ENU_NED @ rotation_from_quaternion(q) @ _FLU_FRD
    return _euler_zyx(rot_ned_frd)


# --- geodetic ------------------------------------------------------------------
@dataclass(frozen=True)
class GeoFrame:
    """MAVLink's integer geodetic fields <-> the ENU ``map`` frame of one anchor.

    MAVLink heights here are AMSL (GLOBAL_POSITION_INT.alt, MAV_FRAME_GLOBAL_INT). The
    stack's convention (docs/ARCHITECTURE.md) is ``z = altitude - anchor.altitude``
    exactly, the same datum as the terrain raster, so heights above terrain stay right;
    x and y are the tangent-plane east and north (pymap3d). Dropping the tangent plane's
    curvature term from z (about 8 cm at 1 km, 0.7 m at 3 km) is what keeps z consistent
    with the DEM.
    """

    anchor: GeoAnchor

    def global_int_to_enu(self, lat_e7: int, lon_e7: int, alt_mm: int) -> np.ndarray:
        """GLOBAL_POSITION_INT (degE7, degE7, mm AMSL) -> map [m]."""
        return self.geodetic_to_enu(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)

    def geodetic_to_enu(self, latitude: float, longitude: float, altitude: float) -> np.ndarray:
        """(deg, deg, m AMSL) -> map [m]."""
        e, n, _ = self.anchor.to_enu(latitude, longitude, altitude)
        return np.array([float(e), float(n), float(altitude) - self.anchor.altitude])

    def enu_to_geodetic(self, position) -> tuple[float, float, float]:
        """ENU [m] -> (lat deg, lon deg, alt m AMSL)."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"expected a finite ENU position (3,), got {position!r}")
        lat, lon, _ = self.anchor.to_geodetic(p[0], p[1], p[2])
        return float(lat), float(lon), float(p[2]) + self.anchor.altitude

    def enu_to_global_int(self, position) -> tuple[int, int, float]:
        """ENU [m] -> (lat degE7, lon degE7, alt m AMSL) for SET_POSITION_TARGET_GLOBAL_INT."""
        lat, lon, alt = self.enu_to_geodetic(position)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt


# --- the vehicle state in map --------------------------------------------------
@dataclass(frozen=True)
class EnuState:
    """Vehicle state in the ENU ``map`` frame, from MAVLink telemetry."""

    position: np.ndarray                          # (3,) [m]
    velocity: np.ndarray                          # (3,) ENU [m/s]
    yaw: float                                    # ENU [rad]
    yaw_rate: float                               # ENU [rad/s]
    orientation: tuple[float, float, float, float]  # FLU body in ENU (x, y, z, w)
    body_rates_flu: tuple[float, float, float]    # [rad/s]


def enu_state(telemetry, geo: GeoFrame) -> EnuState | None:
    """ENU state from a :class:`mavlink_bridge.telemetry.VehicleTelemetry` (position from
    GLOBAL_POSITION_INT through the anchor, attitude from ATTITUDE; without ATTITUDE, level
    with GLOBAL_POSITION_INT's heading, or east if that is unknown too). None until a
    global position has arrived."""
    t = telemetry
    if t.latitude is None or t.altitude_amsl is None:
        return None
    position = geo.geodetic_to_enu(t.latitude, t.longitude, t.altitude_amsl)
    # LOCAL_POSITION_NED of the same sample (same time_boot_ms) carries the position as
    # float metres; GLOBAL_POSITION_INT's 1e-7 deg (about 1 cm) steps, differenced over
    # 40 ms, read as 0.3 m/s of speed noise. Its origin is the home point's local position.
    local, home_local = getattr(t, "local_position_ned", None), getattr(t, "home_local_ned", None)
    if (local is not None and home_local is not None and t.home_latitude is not None
            and getattr(t, "local_time_boot_ms", -1) == t.time_boot_ms):
        home = geo.geodetic_to_enu(t.home_latitude, t.home_longitude, t.home_altitude)
        position = home + ned_to_enu(np.subtract(local, home_local))
    velocity = ned_to_enu(t.velocity_ned if t.velocity_ned is not None else (0.0, 0.0, 0.0))
    if t.roll is not None:
        orientation = attitude_ned_to_enu_quaternion(t.roll, t.pitch, t.yaw)
        yaw = yaw_ned_to_enu(t.yaw)
        rates = frd_to_flu(t.body_rates_frd)
        body_rates = (float(rates[0]), float(rates[1]), float(rates[2]))
    else:
        heading = getattr(t, "heading", None)
        yaw = yaw_ned_to_enu(heading) if heading is not None else 0.0
        orientation = yaw_quaternion(yaw)
        body_rates = (0.0, 0.0, 0.0)
    return EnuState(position, velocity, yaw, body_rates[2], orientation, body_rates)


# --- camera captures ------------------------------------------------------------
def odometry_twist(state: EnuState, orientation: str
                   ) -> tuple[tuple[float, float, float, float], tuple[float, ...], tuple[float, ...]]:
    """The odometry's orientation and base_link twist: ``yaw`` the heading-only base_link
    sim_uav flies, ``full`` the autopilot's attitude (velocity rotated into the body)."""
    if orientation == "yaw":
        return heading_body_twist(state.yaw, state.velocity, state.yaw_rate)
    q = state.orientation
    return q, tuple(rotation_from_quaternion(q).T @ state.velocity), state.body_rates_flu


def yaw_from_mavlink_quaternion(q_wxyz) -> float:
    """ENU yaw of a MAVLink attitude quaternion (w, x, y, z; FRD body in NED), e.g.
    CAMERA_IMAGE_CAPTURED.q. ValueError if it is zero or not finite."""
    w, x, y, z = (float(c) for c in q_wxyz)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-6:
        raise ValueError(f"invalid attitude quaternion {list(q_wxyz)} (zero or not finite)")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    yaw_ned = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw_ned_to_enu(yaw_ned)
