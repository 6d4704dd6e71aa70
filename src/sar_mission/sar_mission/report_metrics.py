"""Mission report, numbers: motion from odometry finite differences, the time eta reaches a
level, and the JSON-safe helpers every report module shares (pure: no rclpy, no plotting).

Velocities sit on the midpoints of consecutive odometry samples, accelerations on the
midpoints of those. Horizontal acceleration is the rate of change of horizontal speed,
``d|v_h|/dt`` (the quantity Table 2's ``a_h`` limits bound: positive speeding up, negative
braking), taken where the UAV moves at 0.5 m/s or more; the magnitude of the horizontal
acceleration vector (centripetal part included) is kept beside it. Heights above terrain
are odometry z minus the bilinearly sampled ``/terrain/elevation``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sar_common.presets import UavLimits
from sar_mission.mcap_data import Raster, RunData, StatusSeries, Track

ETA_LEVELS = (0.5, 0.8)
# Speed changes and turn rates are only meaningful while the UAV actually moves: near
# standstill the direction of the chord velocity jumps and d|v_h|/dt is not defined.
SPEED_CHANGE_MIN_SPEED = 0.5  # [m/s]
TURN_RATE_MIN_SPEED = 1.0  # [m/s]


@dataclass
class Motion:
    """Finite-difference motion of one UAV."""

    t_v: np.ndarray          # velocity times (sample midpoints) [s]
    v_h: np.ndarray          # horizontal speed [m/s]
    v_z: np.ndarray          # vertical speed [m/s]
    t_a: np.ndarray          # acceleration times [s]
    a_h: np.ndarray          # d|v_h|/dt [m/s^2], NaN below SPEED_CHANGE_MIN_SPEED
    v_h_a: np.ndarray        # horizontal speed at t_a [m/s]
    a_h_vec: np.ndarray      # |d v_h / dt| [m/s^2]
    a_z: np.ndarray          # vertical acceleration [m/s^2]
    turn_rate: np.ndarray    # heading rate of the horizontal velocity at t_a [rad/s], NaN when slow
    t: np.ndarray            # odometry times [s]
    height: np.ndarray | None  # height above terrain at t [m]
    distance_h: float        # [m]
    distance_3d: float       # [m]


def height_above_terrain(track: Track, terrain: Raster | None) -> np.ndarray | None:
    """Odometry z minus the bilinear terrain at the UAV (NaN over cells without data)."""
    if terrain is None or len(track) == 0:
        return None
    ground = terrain.grid.sample_bilinear(terrain.values, track.position[:, 0], track.position[:, 1])
    return track.position[:, 2] - ground


def motion(track: Track, terrain: Raster | None) -> Motion:
    """The finite-difference motion of ``track``, with heights above ``terrain`` when it is known."""
    t, p = track.t, track.position
    dt = np.diff(t)
    dp = np.diff(p, axis=0)
    vel = dp / dt[:, None] if dt.size else np.zeros((0, 3))
    t_v = 0.5 * (t[1:] + t[:-1])
    v_h = np.hypot(vel[:, 0], vel[:, 1])
    dt_v = np.diff(t_v)
    v_h_a = 0.5 * (v_h[1:] + v_h[:-1])
    if dt_v.size:
        a_h = np.where(v_h_a >= SPEED_CHANGE_MIN_SPEED, np.diff(v_h) / dt_v, np.nan)
        a_vec = np.diff(vel[:, :2], axis=0) / dt_v[:, None]
        a_z = np.diff(vel[:, 2]) / dt_v
        heading = np.arctan2(vel[:, 1], vel[:, 0])
        dpsi = np.angle(np.exp(1j * np.diff(heading)))
        moving = (v_h[1:] >= TURN_RATE_MIN_SPEED) & (v_h[:-1] >= TURN_RATE_MIN_SPEED)
        turn = np.where(moving, dpsi / dt_v, np.nan)
    else:
        a_h = a_z = turn = np.zeros(0)
        a_vec = np.zeros((0, 2))
    return Motion(
        t_v=t_v, v_h=v_h, v_z=vel[:, 2], t_a=0.5 * (t_v[1:] + t_v[:-1]), a_h=a_h, v_h_a=v_h_a,
        a_h_vec=np.hypot(a_vec[:, 0], a_vec[:, 1]), a_z=a_z, turn_rate=turn, t=t,
        height=height_above_terrain(track, terrain),
        distance_h=horizontal_distance(p),
        distance_3d=float(np.linalg.norm(dp, axis=1).sum()),
    )


def horizontal_distance(position: np.ndarray) -> float:
    """Horizontal length [m] of the polyline through ``position`` ((n, 2 or 3) map x, y[, z])."""
    step = np.diff(position[:, :2], axis=0)
    return float(np.hypot(step[:, 0], step[:, 1]).sum())


def speed_change_allowance(m: Motion, lim: UavLimits) -> np.ndarray:
    """Discretisation error bound of the finite-difference ``d|v_h|/dt`` in a turn [m/s^2].

    A chord velocity is the mean of the velocities at its ends; in a turn its length is
    ``|v| cos(dpsi / 2)`` with ``dpsi`` the heading change over the step, so when the
    lateral acceleration ``a_lat`` changes from one step to the next the chord speed
    changes by up to ``dt * a_lat**2 / (8 |v|)`` more than the true speed. ``a_lat`` is
    bounded by ``max(|a_h_min|, a_h_max)``.
    """
    a_abs = max(abs(lim.horizontal_accel_min), abs(lim.horizontal_accel_max))
    dt = np.diff(m.t_v)
    return dt * a_abs**2 / (8.0 * np.maximum(m.v_h_a, SPEED_CHANGE_MIN_SPEED))


def time_to_level(t: np.ndarray, values: np.ndarray, level: float, t0: float = 0.0) -> float | None:
    """First time (relative to ``t0``) ``values`` reaches ``level``, linearly interpolated."""
    ok = np.isfinite(values)
    t, values = t[ok], values[ok]
    above = np.nonzero(values >= level)[0]
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0] - t0)
    v0, v1 = values[i - 1], values[i]
    frac = (level - v0) / (v1 - v0)
    return float(t[i - 1] + frac * (t[i] - t[i - 1]) - t0)


def eta_figures(status: StatusSeries | None, t0: float) -> dict[str, float | None]:
    """The final eta and the times (from ``t0``) it reaches each of ``ETA_LEVELS`` (keys
    ``final``, ``time_to_0_5_s``, ``time_to_0_8_s``); each None without a status."""
    times = {f"time_to_{str(level).replace('.', '_')}_s": time_to_level(status.t, status.eta, level, t0)
             if status else None for level in ETA_LEVELS}
    return {"final": float(status.eta[-1]) if status else None, **times}


def json_safe(x: Any) -> Any:
    """JSON-safe value: numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _has_finite(a: np.ndarray | None) -> bool:
    return a is not None and a.size > 0 and bool(np.isfinite(a).any())


def nan_max(a: np.ndarray | None) -> float | None:
    """Largest finite value of ``a``; None when it has none (likewise nan_min, nan_mean)."""
    return float(np.nanmax(a)) if _has_finite(a) else None


def nan_min(a: np.ndarray | None) -> float | None:
    return float(np.nanmin(a)) if _has_finite(a) else None


def nan_mean(a: np.ndarray | None) -> float | None:
    return float(np.nanmean(a)) if _has_finite(a) else None


def per_uav(values: dict[str, float], uav: str, default: float | None = None) -> float | None:
    """``values[uav]``, else the value for every UAV (key ``"*"``), else ``default``."""
    return values.get(uav, values.get("*", default))


def recorded_min_height(run: RunData, uav: str) -> float | None:
    """The minimum height above terrain ``uav`` flew under, from the recording: its controller's
    limit as ``controller/status`` published it once the search area was known, else the
    recorded /search/area's (the scenario's: the one source of the limit), else None."""
    series = run.controllers.get(uav)
    if series is not None and series.last.get("search_area") == "yes":
        try:
            value = float(series.last.get("min_height_above_terrain", "nan"))
        except ValueError:
            value = math.nan
        if math.isfinite(value):
            return value
    return float(run.area.min_height_above_terrain) if run.area else None
