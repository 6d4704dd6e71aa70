"""Shared helpers of the controller tests: synthetic terrains, routes and a closed loop.

The vehicle is ``sim_uav.kinematics`` (the simulator's point mass) when it is
importable, else a minimal first-order integrator with the same limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sar_common.grid import GridSpec
from sar_common.presets import UavLimits
from sar_common.safety import SafetyLimits

from mpc_controller.controller import VehicleState
from mpc_controller.route_tracking import Route, Terrain

from sim_uav import kinematics as _kin  # the simulator's vehicle model

DT = 0.1
TAU = 0.7  # sim_uav's default velocity time constant [s]


# --- terrains ---------------------------------------------------------------------
def grid_for(extent: float = 1200.0, resolution: float = 10.0) -> GridSpec:
    n = int(round(2 * extent / resolution))
    return GridSpec(-extent, -extent, resolution, n, n)


def flat(grid: GridSpec, height: float = 0.0) -> Terrain:
    return Terrain(grid, np.full(grid.shape, height))


def ridge(grid: GridSpec, x0: float, height: float, width: float, base: float = 0.0) -> Terrain:
    """A ridge across the x axis (along y) at ``x = x0``, Gaussian profile."""
    x, _ = grid.meshgrid()
    return Terrain(grid, base + height * np.exp(-(((x - x0) / width) ** 2)))


def cliff(grid: GridSpec, x0: float, height: float, base: float = 0.0) -> Terrain:
    """A vertical step up of ``height`` at ``x = x0``."""
    x, _ = grid.meshgrid()
    return Terrain(grid, base + np.where(x >= x0, height, 0.0))


def doline(grid: GridSpec, cx: float, cy: float, depth: float, radius: float, base: float = 0.0) -> Terrain:
    """A round sinkhole (karst doline) with steep walls."""
    x, y = grid.meshgrid()
    r = np.hypot(x - cx, y - cy)
    return Terrain(grid, base - depth * np.clip(1.5 - 1.5 * (r / radius) ** 2, 0.0, 1.0))


def random_terrain(grid: GridSpec, rng: np.random.Generator, features: int = 4,
                   x_range: tuple[float, float] = (50.0, 700.0)) -> Terrain:
    """A mix of ridges, cliffs, dolines and rolling hills (features across the x axis)."""
    x, y = grid.meshgrid()
    z = rng.uniform(-30, 30) + 15.0 * np.sin(x / rng.uniform(80, 300)) * np.cos(y / rng.uniform(80, 300))
    for _ in range(features):
        kind = rng.integers(0, 3)
        cx = rng.uniform(*x_range)
        if kind == 0:
            z = z + rng.uniform(20, 120) * np.exp(-(((x - cx) / rng.uniform(8, 60)) ** 2))
        elif kind == 1:
            z = z + np.where(x >= cx, rng.uniform(-40, 60), 0.0)
        else:
            r = np.hypot(x - cx, y - rng.uniform(-50, 50))
            rad = rng.uniform(30, 120)
            z = z - rng.uniform(20, 80) * np.clip(1.5 - 1.5 * (r / rad) ** 2, 0.0, 1.0)
    return Terrain(grid, z)


# --- routes -----------------------------------------------------------------------
def straight_route(length: float = 2000.0, heading: float = 0.0, spacing: float = 5.0,
                   start: tuple[float, float] = (0.0, 0.0)) -> Route:
    s = np.arange(0.0, length + spacing, spacing)
    pts = np.column_stack([start[0] + s * math.cos(heading), start[1] + s * math.sin(heading)])
    return Route(pts, np.full(len(s), heading))


def arc_route(radius: float, sweep: float, spacing: float = 5.0, lead: float = 100.0) -> Route:
    """A straight lead-in along +x, then a left turn of ``sweep`` radians, then straight."""
    pts = [np.array([-lead + s, 0.0]) for s in np.arange(0.0, lead, spacing)]
    hd = [0.0] * len(pts)
    n = max(2, int(radius * sweep / spacing))
    for a in np.linspace(0.0, sweep, n):
        pts.append(np.array([radius * math.sin(a), radius * (1 - math.cos(a))]))
        hd.append(a)
    end, h = pts[-1], sweep
    for s in np.arange(spacing, 2000.0, spacing):
        pts.append(end + s * np.array([math.cos(h), math.sin(h)]))
        hd.append(h)
    return Route(np.array(pts), np.array(hd))


# --- closed loop -------------------------------------------------------------------
@dataclass
class Trace:
    t: np.ndarray
    position: np.ndarray      # (K, 3)
    velocity: np.ndarray      # (K, 3)
    yaw: np.ndarray
    ground: np.ndarray
    setpoint: np.ndarray      # (K-1, 3) commanded velocities
    yaw_rate_cmd: np.ndarray
    modes: list
    interventions: list       # per step, list of names

    @property
    def height_above_terrain(self) -> np.ndarray:
        return self.position[:, 2] - self.ground


def _vehicle_step(limits: UavLimits, p: np.ndarray, v: np.ndarray, yaw: float, cmd: np.ndarray,
                  yaw_rate: float, dt: float) -> tuple[np.ndarray, np.ndarray, float]:
    st = _kin.VehicleState(x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2], yaw=yaw)
    nxt = _kin.step(st, _kin.Setpoint(cmd[0], cmd[1], cmd[2], yaw_rate), limits, dt, TAU)
    return np.array([nxt.x, nxt.y, nxt.z]), np.array([nxt.vx, nxt.vy, nxt.vz]), nxt.yaw


def fly(controller, terrain: Terrain, route: Route, start: np.ndarray, duration: float,
        start_velocity: np.ndarray | None = None, start_yaw: float | None = None,
        safety: SafetyLimits | None = None) -> Trace:
    """Closed loop of ``controller`` (MPC or simple) with the vehicle model for ``duration`` s."""
    controller.set_terrain(terrain)
    if safety is not None:
        controller.set_safety(safety)
    controller.set_route(route)
    limits = controller.uav
    p = np.asarray(start, dtype=float).copy()
    v = np.zeros(3) if start_velocity is None else np.asarray(start_velocity, dtype=float).copy()
    yaw = float(route.project(p[:2]).heading if start_yaw is None else start_yaw)
    steps = int(round(duration / DT))
    ts, ps, vs, yaws, cmds, rates, modes, notes = [0.0], [p.copy()], [v.copy()], [yaw], [], [], [], []
    for k in range(steps):
        t = k * DT
        cmd = controller.step(VehicleState(t, p.copy(), v.copy(), yaw), DT)
        assert np.all(np.isfinite(cmd.velocity)) and math.isfinite(cmd.yaw_rate)
        p, v, yaw = _vehicle_step(limits, p, v, yaw, cmd.velocity, cmd.yaw_rate, DT)
        ts.append(t + DT); ps.append(p.copy()); vs.append(v.copy()); yaws.append(yaw)
        cmds.append(cmd.velocity.copy()); rates.append(cmd.yaw_rate); modes.append(cmd.mode)
        notes.append(list(cmd.guard.interventions) if cmd.guard is not None else [])
    pos = np.array(ps)
    return Trace(np.array(ts), pos, np.array(vs), np.array(yaws), terrain.height(pos[:, 0], pos[:, 1]),
                 np.array(cmds), np.array(rates), modes, notes)


def finite_difference_limits(trace: Trace) -> dict[str, tuple[float, float]]:
    """(min, max) of speeds, accelerations and yaw rate recomputed from the recorded poses
    alone (positions and yaw) with finite differences."""
    dt = np.diff(trace.t)
    vel = np.diff(trace.position, axis=0) / dt[:, None]    # mean velocity over each step
    speed_h = np.hypot(vel[:, 0], vel[:, 1])
    dt2 = 0.5 * (dt[1:] + dt[:-1])
    a_h = np.diff(speed_h) / dt2
    a_v = np.diff(vel[:, 2]) / dt2
    yaw_rate = np.array([math.remainder(d, 2 * math.pi) for d in np.diff(trace.yaw)]) / dt
    return {"speed_h": (speed_h.min(), speed_h.max()), "speed_v": (vel[:, 2].min(), vel[:, 2].max()),
            "accel_h": (a_h.min(), a_h.max()), "accel_v": (a_v.min(), a_v.max()),
            "yaw_rate": (yaw_rate.min(), yaw_rate.max())}


def assert_trace_within_limits(trace: Trace, limits: UavLimits, tol: float = 0.05) -> None:
    """Every limit of the preset holds on the recorded trajectory (finite differences of the
    poses) and on the setpoints: speeds and yaw rate always, and the setpoint changes
    within the acceleration limits on the steps where the guard did not step in."""
    fd = finite_difference_limits(trace)
    assert fd["speed_h"][1] <= limits.horizontal_speed_max + tol, fd
    assert limits.vertical_speed_min - tol <= fd["speed_v"][0] and fd["speed_v"][1] <= limits.vertical_speed_max + tol, fd
    assert limits.horizontal_accel_min - tol <= fd["accel_h"][0] and fd["accel_h"][1] <= limits.horizontal_accel_max + tol, fd
    assert limits.vertical_accel_min - tol <= fd["accel_v"][0] and fd["accel_v"][1] <= limits.vertical_accel_max + tol, fd
    assert max(abs(fd["yaw_rate"][0]), abs(fd["yaw_rate"][1])) <= limits.yaw_rate_max + 1e-9, fd
    sp = trace.setpoint
    sp_h = np.hypot(sp[:, 0], sp[:, 1])
    assert np.all(np.isfinite(sp)) and np.all(np.isfinite(trace.yaw_rate_cmd))
    assert sp_h.max() <= limits.horizontal_speed_max + 1e-9
    assert sp[:, 2].min() >= limits.vertical_speed_min - 1e-9 and sp[:, 2].max() <= limits.vertical_speed_max + 1e-9
    assert np.abs(trace.yaw_rate_cmd).max() <= limits.yaw_rate_max + 1e-9
    calm = np.array([not any(n != "yaw_rate_limit" for n in (a + b))
                     for a, b in zip(trace.interventions[:-1], trace.interventions[1:])])
    d_h = np.diff(sp_h)[calm] / DT
    d_v = np.diff(sp[:, 2])[calm] / DT
    if d_h.size:
        assert d_h.min() >= limits.horizontal_accel_min - 1e-6 and d_h.max() <= limits.horizontal_accel_max + 1e-6
        assert d_v.min() >= limits.vertical_accel_min - 1e-6 and d_v.max() <= limits.vertical_accel_max + 1e-6
