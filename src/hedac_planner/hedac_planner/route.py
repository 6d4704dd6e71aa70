"""The HEDAC turning law and the route it predicts (the planner owns the turning law).

Design: the planner, not the controller, applies the paper's steering rule ("steer the
current direction toward the wanted direction given by the gradient, with at most the
maximal turning velocity"). Per UAV and planning epoch it publishes the reference
heading (the direction of grad u at the UAV) and the ground route the UAV will fly over
the next horizon, predicted here by stepping that law at the UAV's maximum horizontal
speed: at each step turn toward the gradient direction of u at the current predicted
point with ``|yaw rate| <= yaw_rate_max``, then advance along the new heading. The
controllers track this route and choose speed and climb along it.

Route rows are ``(x, y, heading)``; row 0 is the UAV's own position and heading, row k
the prediction after ``k`` steps of ``dt``, whose heading is the direction of the step
that ended there (the law turns first, then advances).

Staying inside the flight area: before each step the law's heading is tested with a
look-ahead of one turning radius plus a step. If the look-ahead (or the next point)
would leave the domain, the route takes the reachable heading closest to the wanted one
that keeps both inside; if none does, it turns at the full rate toward the interior
(found by probing the domain on a circle around the point), and, as a last resort,
turns on the spot (a multirotor can hover and yaw) rather than step outside. A start
point outside the domain steers toward the interior. A vanishing or undefined gradient
keeps the current heading.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from sar_common.geodesy import wrap_angle

GradientFn = Callable[[float, float], tuple[float, float]]
MaskFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

# Directions probed around a point to find the interior of the domain.
_PROBE_DIRECTIONS = 16
# Reachable headings tried when the turning law's heading is unsafe.
_CANDIDATES = 17


def turn_toward(heading: float, desired_heading: float, yaw_rate_max: float, dt: float) -> float:
    """Heading after ``dt`` turning the shortest way toward ``desired_heading``, rate-limited."""
    if not (yaw_rate_max >= 0.0 and dt >= 0.0):
        raise ValueError(f"turn_toward: yaw_rate_max ({yaw_rate_max}) and dt ({dt}) must be >= 0")
    error = float(wrap_angle(desired_heading - heading))
    max_turn = yaw_rate_max * dt
    turn = min(max(error, -max_turn), max_turn)
    return float(wrap_angle(heading + turn))


def inward_direction(domain_mask_fn: MaskFn, x: float, y: float, radii: tuple[float, ...]) -> float | None:
    """Heading toward the interior: mean direction of the probes inside the domain on the
    smallest probing circle that has any; None if no probe is inside."""
    angles = np.arange(_PROBE_DIRECTIONS) * (2.0 * math.pi / _PROBE_DIRECTIONS)
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    for radius in radii:
        inside = np.asarray(domain_mask_fn(x + radius * cos_a, y + radius * sin_a), dtype=bool)
        if inside.any():
            vx, vy = cos_a[inside].sum(), sin_a[inside].sum()
            if math.hypot(vx, vy) < 1e-9:  # symmetric (e.g. a thin corridor): any inside probe
                index = int(np.flatnonzero(inside)[0])
                return float(angles[index])
            return math.atan2(vy, vx)
    return None


def predict_route(
    gradient_fn: GradientFn,
    x: float,
    y: float,
    heading: float,
    speed: float,
    yaw_rate_max: float,
    dt: float,
    steps: int,
    domain_mask_fn: MaskFn | None = None,
    *,
    min_gradient: float = 0.0,
    lookahead: float | None = None,
) -> np.ndarray:
    """(steps + 1, 3) array of predicted ``x, y, heading`` under the turning law.

    ``gradient_fn(x, y) -> (gx, gy)``; a gradient with norm <= ``min_gradient`` or not
    finite keeps the heading. ``domain_mask_fn(xs, ys) -> bool array`` (vectorised)
    defines the flight area; ``lookahead`` [m] defaults to ``speed / yaw_rate_max +
    speed * dt`` (turning radius plus one step).
    """
    values = (x, y, heading, speed, yaw_rate_max, dt)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"predict_route: non-finite input (x, y, heading, speed, yaw_rate_max, dt) = {values}")
    if speed < 0 or yaw_rate_max <= 0 or dt <= 0 or steps < 0:
        raise ValueError(
            f"predict_route: need speed >= 0, yaw_rate_max > 0, dt > 0, steps >= 0; got "
            f"{speed}, {yaw_rate_max}, {dt}, {steps}"
        )
    step_length = speed * dt
    if lookahead is None:
        lookahead = speed / yaw_rate_max + step_length
    max_turn = yaw_rate_max * dt
    probe_radii = tuple(max(lookahead, step_length, 1.0) * f for f in (1.0, 4.0, 16.0, 64.0, 256.0))

    def inside(px: np.ndarray | float, py: np.ndarray | float) -> np.ndarray | bool:
        if isinstance(px, float) and isinstance(py, float):
            return bool(domain_mask_fn(px, py))  # one point: a mask may take floats faster than arrays
        return np.asarray(domain_mask_fn(np.asarray(px, float), np.asarray(py, float)), dtype=bool)

    distances = (step_length, step_length + 0.5 * lookahead, step_length + lookahead)

    def safe(px: float, py: float, h: float) -> bool:
        c, s = math.cos(h), math.sin(h)
        return all(inside(px + d * c, py + d * s) for d in distances)

    route = np.empty((steps + 1, 3))
    px, py, h = float(x), float(y), float(wrap_angle(heading))
    route[0] = (px, py, h)
    for k in range(1, steps + 1):
        gx, gy = gradient_fn(px, py)
        norm = math.hypot(gx, gy) if math.isfinite(gx) and math.isfinite(gy) else 0.0
        desired = math.atan2(gy, gx) if norm > min_gradient else h
        advance = step_length
        if domain_mask_fn is None:
            h = turn_toward(h, desired, yaw_rate_max, dt)
        elif not bool(inside(px, py)):
            # Outside the domain (e.g. taking off from a home point outside it): head in.
            inward = inward_direction(domain_mask_fn, px, py, probe_radii)
            h = turn_toward(h, desired if inward is None else inward, yaw_rate_max, dt)
        else:
            h_law = turn_toward(h, desired, yaw_rate_max, dt)
            if not safe(px, py, h_law):
                offsets = np.linspace(-max_turn, max_turn, _CANDIDATES)
                candidates = wrap_angle(h + offsets)
                order = np.argsort(np.abs(wrap_angle(candidates - desired)))
                chosen = next((float(candidates[i]) for i in order if safe(px, py, float(candidates[i]))), None)
                if chosen is None:
                    inward = inward_direction(domain_mask_fn, px, py, probe_radii)
                    chosen = turn_toward(h, h if inward is None else inward, yaw_rate_max, dt)
                    nx, ny = px + step_length * math.cos(chosen), py + step_length * math.sin(chosen)
                    if not bool(inside(nx, ny)):
                        advance = 0.0  # turn on the spot rather than leave the area
                h_law = chosen
            h = h_law
        px += advance * math.cos(h)
        py += advance * math.sin(h)
        route[k] = (px, py, h)
    return route
