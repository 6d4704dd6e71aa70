"""Point-mass multirotor with heading, honouring the limits of the paper's Table 2.

The vehicle tracks a velocity setpoint (ENU, m/s) and a yaw-rate setpoint (rad/s):

- velocity follows a first-order lag of time constant ``tau`` (exact discretisation,
  so an unsaturated step response reaches 63 % of the step after ``tau``);
- the horizontal acceleration is saturated: its component along the current velocity
  lies in ``[a_h_min, a_h_max]`` (braking .. accelerating) and its magnitude, lateral
  (centripetal) part included, never exceeds ``max(|a_h_min|, a_h_max)``; the change of
  horizontal *speed* per step is also kept inside ``[a_h_min, a_h_max] * dt``;
- the vertical acceleration lies in ``[a_v_min, a_v_max]``;
- horizontal speed <= ``v_h_max``, vertical speed in ``[v_v_min, v_v_max]``;
- yaw integrates the commanded yaw rate clipped to ``omega_max`` (a multirotor turns its
  heading independently of its velocity; the controllers command velocity along it).

Within one step the acceleration is constant, so positions integrate exactly with the
trapezoidal rule and :func:`interpolate` gives the exact state at any instant inside a
step (used for camera captures that fall between steps). Everything is pure and
deterministic: the same inputs give bit-identical outputs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sar_common.presets import UavLimits

# Speeds below this are "at rest": the velocity direction is then undefined.
_REST_SPEED = 1e-9


@dataclass(frozen=True)
class VehicleState:
    """Kinematic state in the ENU map frame (m, m/s, rad, rad/s, s)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    t: float = 0.0

    @property
    def horizontal_speed(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True)
class Setpoint:
    """Velocity setpoint: ENU linear velocity [m/s] and yaw rate [rad/s]."""

    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float = 0.0

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.vx, self.vy, self.vz, self.yaw_rate))


HOVER = Setpoint()


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi]."""
    return math.remainder(angle, 2.0 * math.pi)


def max_horizontal_accel(limits: UavLimits) -> float:
    """Bound on the magnitude of the horizontal acceleration vector [m/s^2]."""
    return max(abs(limits.horizontal_accel_min), limits.horizontal_accel_max)


def sanitize_setpoint(setpoint: Setpoint) -> tuple[Setpoint, bool]:
    """The setpoint, or hover if any component is NaN/inf; the flag is True when rejected."""
    if setpoint.is_finite():
        return setpoint, False
    return HOVER, True


def _check(limits: UavLimits, dt: float, tau: float) -> None:
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    if not (math.isfinite(tau) and tau > 0.0):
        raise ValueError(f"tau must be positive and finite, got {tau}")
    if not (limits.horizontal_accel_min < 0.0 < limits.horizontal_accel_max):
        raise ValueError(f"{limits.name}: need a_h_min < 0 < a_h_max")
    if not (limits.vertical_accel_min < 0.0 < limits.vertical_accel_max):
        raise ValueError(f"{limits.name}: need a_v_min < 0 < a_v_max")
    if not (limits.vertical_speed_min <= 0.0 <= limits.vertical_speed_max):
        raise ValueError(f"{limits.name}: need v_v_min <= 0 <= v_v_max")
    if not (limits.horizontal_speed_max > 0.0 and limits.yaw_rate_max > 0.0):
        raise ValueError(f"{limits.name}: need v_h_max > 0 and omega_max > 0")


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def _horizontal(
    vx: float, vy: float, cx: float, cy: float, limits: UavLimits, dt: float, gain: float
) -> tuple[float, float]:
    """Next horizontal velocity from (vx, vy) towards the command (cx, cy)."""
    v_max = limits.horizontal_speed_max
    a_min = limits.horizontal_accel_min
    a_max = limits.horizontal_accel_max
    a_abs = max_horizontal_accel(limits)

    c_norm = math.hypot(cx, cy)
    if c_norm > v_max:
        cx, cy = cx * v_max / c_norm, cy * v_max / c_norm

    # Unsaturated first-order response, as an acceleration held over the step.
    ax = (cx - vx) * gain / dt
    ay = (cy - vy) * gain / dt

    speed = math.hypot(vx, vy)
    if speed > _REST_SPEED:
        ux, uy = vx / speed, vy / speed
    else:
        # From rest all of the acceleration is "along" the motion it starts.
        a_norm = math.hypot(ax, ay)
        if a_norm == 0.0:
            return vx, vy
        ux, uy = ax / a_norm, ay / a_norm
    a_par = ax * ux + ay * uy
    px, py = ax - a_par * ux, ay - a_par * uy  # lateral part
    a_par = _clip(a_par, a_min, a_max)
    p_norm = math.hypot(px, py)
    p_max = math.sqrt(max(a_abs * a_abs - a_par * a_par, 0.0))
    if p_norm > p_max:
        px, py = px * p_max / p_norm, py * p_max / p_norm
    nx = vx + (a_par * ux + px) * dt
    ny = vy + (a_par * uy + py) * dt

    # Speed limits; shrinking along the ray only reduces |a| (the closest point of the
    # ray to v lies at |v| or below), so the acceleration bounds still hold.
    n_speed = math.hypot(nx, ny)
    high = min(v_max, speed + a_max * dt)
    low = max(0.0, speed + a_min * dt)
    if n_speed > high:
        nx, ny = nx * high / n_speed, ny * high / n_speed
    elif n_speed < low and n_speed > 0.0:
        nx, ny = nx * low / n_speed, ny * low / n_speed
    return nx, ny


def step_flagged(
    state: VehicleState,
    setpoint: Setpoint,
    limits: UavLimits,
    dt: float,
    tau: float,
    ground_z: float = -math.inf,
) -> tuple[VehicleState, bool]:
    """Advance ``state`` by ``dt`` under ``setpoint``; the flag is True if the setpoint
    was rejected (non-finite) and hover was flown instead.

    ``ground_z`` is the terrain height under the vehicle: it cannot sink below it
    (touching down stops the descent).
    """
    _check(limits, dt, tau)
    setpoint, rejected = sanitize_setpoint(setpoint)
    gain = -math.expm1(-dt / tau)  # 1 - exp(-dt/tau), accurate for small dt/tau

    nvx, nvy = _horizontal(state.vx, state.vy, setpoint.vx, setpoint.vy, limits, dt, gain)

    cz = _clip(setpoint.vz, limits.vertical_speed_min, limits.vertical_speed_max)
    az = _clip((cz - state.vz) * gain / dt, limits.vertical_accel_min, limits.vertical_accel_max)
    nvz = _clip(state.vz + az * dt, limits.vertical_speed_min, limits.vertical_speed_max)

    yaw_rate = _clip(setpoint.yaw_rate, -limits.yaw_rate_max, limits.yaw_rate_max)

    nz = state.z + 0.5 * (state.vz + nvz) * dt
    if nz < ground_z:
        nz = ground_z
        nvz = max(nvz, 0.0)

    nxt = VehicleState(
        x=state.x + 0.5 * (state.vx + nvx) * dt,
        y=state.y + 0.5 * (state.vy + nvy) * dt,
        z=nz,
        vx=nvx,
        vy=nvy,
        vz=nvz,
        yaw=wrap_angle(state.yaw + yaw_rate * dt),
        yaw_rate=yaw_rate,
        t=state.t + dt,
    )
    return nxt, rejected


def step(
    state: VehicleState,
    setpoint: Setpoint,
    limits: UavLimits,
    dt: float,
    tau: float,
    ground_z: float = -math.inf,
) -> VehicleState:
    """Advance ``state`` by ``dt`` (see :func:`step_flagged`; NaN setpoints fly hover)."""
    return step_flagged(state, setpoint, limits, dt, tau, ground_z)[0]


def interpolate(before: VehicleState, after: VehicleState, t: float) -> VehicleState:
    """Exact state at ``t`` in ``[before.t, after.t]`` for consecutive states of :func:`step`
    (constant acceleration and yaw rate within a step)."""
    span = after.t - before.t
    if span <= 0.0:
        return after
    s = _clip(t - before.t, 0.0, span)
    if s == 0.0:
        return before
    if s == span:
        return replace(after, t=t)
    f = s / span

    def pos(p0: float, v0: float, v1: float) -> float:
        return p0 + v0 * s + 0.5 * (v1 - v0) / span * s * s

    return VehicleState(
        x=pos(before.x, before.vx, after.vx),
        y=pos(before.y, before.vy, after.vy),
        z=pos(before.z, before.vz, after.vz),
        vx=before.vx + (after.vx - before.vx) * f,
        vy=before.vy + (after.vy - before.vy) * f,
        vz=before.vz + (after.vz - before.vz) * f,
        yaw=wrap_angle(before.yaw + after.yaw_rate * s),
        yaw_rate=after.yaw_rate,
        t=t,
    )
