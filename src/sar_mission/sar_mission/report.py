"""Mission report: ``summary.json`` and plots from one run's MCAP (pure: no rclpy).

Every number is recomputed from the recording (odometry, terrain, search status), not
taken from the nodes' own bookkeeping, so the report is an independent check of a run.
Motion figures come from finite differences of the odometry positions: velocities on
the midpoints of consecutive samples, accelerations on the midpoints of those.
Horizontal acceleration is the rate of change of horizontal speed, ``d|v_h|/dt`` (the
quantity Table 2's ``a_h`` limits bound: positive speeding up, negative braking), taken
where the UAV moves at 0.5 m/s or more and checked with an allowance for the chord
error in turns (:func:`speed_change_allowance`); the magnitude of the horizontal
acceleration vector (centripetal part included) is reported beside it. Heights above terrain are odometry z minus the bilinearly sampled
``/terrain/elevation``.

summary.json layout (units in the key names; null where a quantity is unavailable)::

    headline:   final_eta, time_to_eta_0.5, time_to_eta_0.8 [s], sim_duration_s,
                real_time_factor, distance_flown_total_m, violation_count (top-level keys)
    run:        mcap, run_id, uavs, sim_start_s, sim_end_s, sim_duration_s, wall_time_s,
                real_time_factor, status_valid
    eta:        final, time_to_0_5_s, time_to_0_8_s (from sim start, linear interpolation)
    distance_flown_m: total, per_uav          (horizontal, from odometry)
    images:     total, per_uav                 (last /search/status)
    uavs.<id>:  preset, odometry_samples, distance_flown_m, distance_flown_3d_m,
                distance_flown_status_m, images, eta_contribution,
                horizontal_speed_m_s {max, limit_max}, vertical_speed_m_s {min, max, limit_min,
                limit_max}, horizontal_accel_m_s2 {min, max, limit_min, limit_max},
                horizontal_accel_magnitude_m_s2 {max}, vertical_accel_m_s2 {min, max, limit_min,
                limit_max}, turn_rate_rad_s {max, limit_max}, height_above_terrain_m {min, mean,
                limit_min, goal, mean_minus_goal}, altitude_m {max, limit_max}, no_fly_time_s,
                max_outside_flight_area_m, controller {solves, fallbacks, guard_interventions,
                solver_status, solve_time_ms {mean, p95, max}} (keys present only if published)
    violations: [{uav, quantity, bound, value, limit, time_s, first_time_s, samples}]  (empty when
                all good; value/time_s: the worst sample, first_time_s: the first one beyond)
    tolerances: the margins applied before a value counts as a violation
    comparison: [{label, mcap, final_eta, time_to_0_5_s, time_to_0_8_s}]   (with compare_with)
    notes:      strings (missing presets, topics absent from the recording)
    sensing_model: (MCAP metadata ``sensing_model``, written by run_mission) recall_table,
                recall_table_sha256, recall_table_reason, recall_table_gsd_cm [min, max],
                coverage_model, detector_in_loop, nadir_gsd_cm_min_goal {uav: [min, goal]},
                capture_interval_s {uav}, capture_nadir_gsd_cm {uav: {mean, max,
                fraction_beyond_table}}; null without the record
    detection:  (only when the MCAP holds /<uav>/detections) match_radius_m, people, people_in_view,
                images, detections_total, detections_georeferenced, detections_matched, tp, fp, fn,
                fn_in_view, precision, recall, recall_in_view, final_detected_fraction,
                first_detections [{person, t_s, uav, x_m, y_m, distance_m, score}],
                detected_fraction {t_s, fraction}, final_eta, eta_at_first_detections;
                plotted in figure14.png (see :func:`detection_evaluation`)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import shapely
import yaml
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LightSource, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from sar_common.presets import UavLimits, uav_limits
from sar_mission.mcap_data import (AreaData, DetectionData, Raster, RunData, Track, link_summary, load_run,
                                   metadata_record, mission_events, recording_losses)

DPI = 110
ETA_LEVELS = (0.5, 0.8)
# A value counts as a violation only beyond limit +/- max(REL * |limit|, ABS):
# finite differences of a correctly limited trajectory land on the limit to rounding.
TOLERANCE_REL = 0.01
TOLERANCE_ABS = {"speed": 0.05, "accel": 0.05, "height": 0.1, "altitude": 0.1}
# Speed changes and turn rates are only meaningful while the UAV actually moves: near
# standstill the direction of the chord velocity jumps and d|v_h|/dt is not defined.
SPEED_CHANGE_MIN_SPEED = 0.5  # [m/s]
TURN_RATE_MIN_SPEED = 1.0  # [m/s]
ZONE_COLOR = "#8e0152"  # zones share one colour, distinct from the trajectories and no-fly red
_GENERIC_STEMS = {"run", "mission", "recording", "record", "bag"}


# --- motion analysis -----------------------------------------------------------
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
        distance_h=float(np.hypot(dp[:, 0], dp[:, 1]).sum()),
        distance_3d=float(np.linalg.norm(dp, axis=1).sum()),
    )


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


# --- summary -------------------------------------------------------------------
def _finite(x: Any) -> Any:
    """JSON-safe value: numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _nanmax(a: np.ndarray | None) -> float | None:
    if a is None or a.size == 0 or not np.isfinite(a).any():
        return None
    return float(np.nanmax(a))


def _nanmin(a: np.ndarray | None) -> float | None:
    if a is None or a.size == 0 or not np.isfinite(a).any():
        return None
    return float(np.nanmin(a))


def _per_uav(values: dict[str, float], uav: str, default: float | None = None) -> float | None:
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


def _tol(limit: float, kind: str) -> float:
    return max(TOLERANCE_REL * abs(limit), TOLERANCE_ABS[kind])


class _Violations:
    def __init__(self) -> None:
        self.items: list[dict] = []

    def check(self, uav: str, quantity: str, t: np.ndarray, values: np.ndarray | None,
              limit: float | None, bound: str, kind: str, allowance: np.ndarray | float = 0.0) -> None:
        """Record the worst sample beyond ``limit`` (bound 'max' or 'min'), if any.

        ``allowance`` (per sample or scalar) widens the tolerance where the measurement
        itself is known to be less accurate.
        """
        if limit is None or values is None or values.size == 0 or not math.isfinite(limit):
            return
        finite = np.isfinite(values)
        if not finite.any():
            return
        vals = np.where(finite, values, -np.inf if bound == "max" else np.inf)
        i = int(np.argmax(vals) if bound == "max" else np.argmin(vals))
        tol = _tol(limit, kind) + np.asarray(allowance)
        beyond = vals > limit + tol if bound == "max" else vals < limit - tol
        if beyond.any():
            self.items.append({
                "uav": uav, "quantity": quantity, "bound": bound, "value": float(vals[i]),
                "limit": float(limit), "time_s": float(t[i]),
                "first_time_s": float(t[int(np.argmax(beyond))]), "samples": int(beyond.sum()),
            })


def _controller_summary(run: RunData, uav: str) -> dict | None:
    series = run.controllers.get(uav)
    if series is None:
        return None
    out: dict[str, Any] = {}
    for key in ("solves", "fallbacks", "guard_interventions"):
        if key in series.values and np.isfinite(series.values[key]).any():
            out[key] = int(series.values[key][np.isfinite(series.values[key])][-1])
    if "solver_status" in series.last:
        out["solver_status"] = series.last["solver_status"]
    if "solve_time_mean_ms" in series.values:
        # the controller's own statistics over every solve (status is published every N steps)
        last = {key: series.values[key][np.isfinite(series.values[key])] for key in
                ("solve_time_mean_ms", "solve_time_p95_ms", "max_solve_time_ms", "solve_cpu_mean_ms", "solve_cpu_p95_ms")
                if key in series.values}
        if all(v.size for v in last.values()):
            out["solve_time_ms"] = {"mean": float(last["solve_time_mean_ms"][-1]),
                                    "p95": float(last["solve_time_p95_ms"][-1]),
                                    "max": float(last["max_solve_time_ms"][-1])}
            if "solve_cpu_mean_ms" in last:
                out["solve_cpu_ms"] = {"mean": float(last["solve_cpu_mean_ms"][-1]),
                                       "p95": float(last["solve_cpu_p95_ms"][-1])}
    elif "solve_time_ms" in series.values:
        st = series.values["solve_time_ms"]
        st = st[np.isfinite(st)]
        if st.size:
            out["solve_time_ms"] = {"mean": float(st.mean()), "p95": float(np.percentile(st, 95)), "max": float(st.max())}
    out["messages"] = int(series.t.size)
    return out


def _geofence(track: Track, area: AreaData | None) -> tuple[float | None, float | None]:
    """(seconds inside no-fly zones, max distance outside the flight area after first entering it)."""
    if area is None or len(track) == 0:
        return None, None
    x, y = track.position[:, 0], track.position[:, 1]
    dt = np.diff(track.t, append=track.t[-1])
    no_fly = 0.0
    for zone in area.no_fly_zones:
        if len(zone) >= 3:
            inside = shapely.contains_xy(shapely.Polygon(zone), x, y)
            no_fly += float(dt[inside].sum())
    outside_max = None
    if len(area.flight_area) >= 3:
        fence = shapely.Polygon(area.flight_area)
        inside = shapely.contains_xy(fence, x, y)
        if inside.any():
            after = np.arange(x.size) >= int(np.argmax(inside))
            out = after & ~inside
            outside_max = 0.0
            if out.any():
                pts = shapely.points(x[out], y[out])
                outside_max = float(shapely.distance(fence, pts).max())
    return no_fly, outside_max


def summarize(
    run: RunData,
    limits: dict[str, UavLimits],
    wall_time_s: float | None = None,
    goal_heights: dict[str, float] | None = None,
    min_heights: dict[str, float] | None = None,
) -> dict:
    """The run's summary (see the module docstring); ``limits`` maps UAV ids to presets.

    ``goal_heights`` and ``min_heights`` map UAV ids (or ``"*"``) to the MPC goal height
    and the minimum height above terrain [m]; the minimum defaults to the recorded one
    (:func:`recorded_min_height`), an override only for runs recorded without it.
    """
    goal_heights = goal_heights or {}
    min_heights = min_heights or {}
    notes: list[str] = []
    t0 = run.t_start
    duration = run.sim_duration
    summary: dict[str, Any] = {}
    if wall_time_s is not None and not (wall_time_s > 0 and math.isfinite(wall_time_s)):
        raise ValueError(f"wall_time_s must be a positive number, got {wall_time_s}")
    status = run.status
    summary["run"] = {
        "mcap": str(run.path),
        "run_id": status.run_id if status else None,
        "uavs": list(run.uav_ids),
        "sim_start_s": t0,
        "sim_end_s": run.t_end,
        "sim_duration_s": duration,
        "wall_time_s": wall_time_s,
        "real_time_factor": duration / wall_time_s if wall_time_s else None,
        "status_valid": bool(status.valid.all()) if status else None,
    }
    if status is None:
        notes.append("no /search/status in the recording: eta and images unavailable")
        summary["eta"] = {"final": None, "time_to_0_5_s": None, "time_to_0_8_s": None}
    else:
        summary["eta"] = {
            "final": float(status.eta[-1]),
            **{f"time_to_{str(level).replace('.', '_')}_s": time_to_level(status.t, status.eta, level, t0)
               for level in ETA_LEVELS},
        }
    if run.terrain is None:
        notes.append("no /terrain/elevation in the recording: heights above terrain unavailable")

    violations = _Violations()
    uavs: dict[str, Any] = {}
    motions: dict[str, Motion] = {}
    max_alt = run.area.max_altitude if run.area and run.area.max_altitude > 0 else None
    for uav in run.uav_ids:
        lim = limits.get(uav)
        if lim is None:
            notes.append(f"{uav}: no UAV preset given, kinematic limits not checked")
        entry: dict[str, Any] = {"preset": lim.name if lim else None}
        track = run.tracks.get(uav)
        last = status.uavs.get(uav) if status else None
        if last is not None:
            entry["images"] = int(last.images[np.isfinite(last.images)][-1]) if np.isfinite(last.images).any() else None
            entry["eta_contribution"] = _nanmax(last.eta_contribution[-1:])
            entry["distance_flown_status_m"] = _nanmax(last.distance_flown[-1:])
        if track is None or len(track) < 2:
            notes.append(f"{uav}: fewer than two odometry samples, motion not analysed")
            entry["odometry_samples"] = 0 if track is None else len(track)
            entry["controller"] = _controller_summary(run, uav)
            uavs[uav] = entry
            continue
        m = motion(track, run.terrain)
        motions[uav] = m
        g = _per_uav(goal_heights, uav)
        h_min = _per_uav(min_heights, uav, recorded_min_height(run, uav))
        entry.update({
            "odometry_samples": len(track),
            "distance_flown_m": m.distance_h,
            "distance_flown_3d_m": m.distance_3d,
            "horizontal_speed_m_s": {"max": _nanmax(m.v_h), "limit_max": lim.horizontal_speed_max if lim else None},
            "vertical_speed_m_s": {
                "min": _nanmin(m.v_z), "max": _nanmax(m.v_z),
                "limit_min": lim.vertical_speed_min if lim else None,
                "limit_max": lim.vertical_speed_max if lim else None,
            },
            "horizontal_accel_m_s2": {
                "min": _nanmin(m.a_h), "max": _nanmax(m.a_h),
                "limit_min": lim.horizontal_accel_min if lim else None,
                "limit_max": lim.horizontal_accel_max if lim else None,
            },
            "horizontal_accel_magnitude_m_s2": {"max": _nanmax(m.a_h_vec)},
            "vertical_accel_m_s2": {
                "min": _nanmin(m.a_z), "max": _nanmax(m.a_z),
                "limit_min": lim.vertical_accel_min if lim else None,
                "limit_max": lim.vertical_accel_max if lim else None,
            },
            "turn_rate_rad_s": {
                "max": _nanmax(np.abs(m.turn_rate)), "limit_max": lim.yaw_rate_max if lim else None,
            },
            "height_above_terrain_m": {
                "min": _nanmin(m.height),
                "mean": float(np.nanmean(m.height)) if m.height is not None and np.isfinite(m.height).any() else None,
                "limit_min": h_min, "goal": g,
                # the GSD, and so the recall the coverage model credits, follow the height actually flown
                "mean_minus_goal": (float(np.nanmean(m.height)) - g
                                    if g is not None and m.height is not None and np.isfinite(m.height).any()
                                    else None),
            },
            "altitude_m": {"max": _nanmax(track.position[:, 2]), "limit_max": max_alt},
        })
        no_fly, outside = _geofence(track, run.area)
        entry["no_fly_time_s"] = no_fly
        entry["max_outside_flight_area_m"] = outside
        entry["controller"] = _controller_summary(run, uav)
        uavs[uav] = entry

        if lim is not None:
            violations.check(uav, "horizontal_speed", m.t_v, m.v_h, lim.horizontal_speed_max, "max", "speed")
            violations.check(uav, "vertical_speed", m.t_v, m.v_z, lim.vertical_speed_max, "max", "speed")
            violations.check(uav, "vertical_speed", m.t_v, m.v_z, lim.vertical_speed_min, "min", "speed")
            allow = speed_change_allowance(m, lim)
            violations.check(uav, "horizontal_accel", m.t_a, m.a_h, lim.horizontal_accel_max, "max", "accel", allow)
            violations.check(uav, "horizontal_accel", m.t_a, m.a_h, lim.horizontal_accel_min, "min", "accel", allow)
            violations.check(uav, "vertical_accel", m.t_a, m.a_z, lim.vertical_accel_max, "max", "accel")
            violations.check(uav, "vertical_accel", m.t_a, m.a_z, lim.vertical_accel_min, "min", "accel")
        if m.height is not None and not np.isfinite(m.height).any():
            notes.append(f"{uav}: never over recorded terrain, height above terrain unknown")
        elif h_min is not None and m.height is not None:
            # The take-off climb is not a violation: check from the first time at h_min on.
            reached = np.nonzero(m.height >= h_min - _tol(h_min, "height"))[0]
            if reached.size == 0:
                violations.items.append({
                    "uav": uav, "quantity": "height_above_terrain", "bound": "min",
                    "value": _nanmax(m.height), "limit": h_min, "time_s": None,
                    "first_time_s": None, "samples": int(np.isfinite(m.height).sum()),
                    "detail": "never reached the minimum height above terrain",
                })
            else:
                i0 = int(reached[0])
                violations.check(uav, "height_above_terrain", m.t[i0:], m.height[i0:], h_min, "min", "height")
        violations.check(uav, "altitude", track.t, track.position[:, 2], max_alt, "max", "altitude")
        if no_fly:
            violations.items.append({
                "uav": uav, "quantity": "no_fly_zone", "bound": "max", "value": no_fly, "limit": 0.0,
                "time_s": None, "first_time_s": None, "samples": None, "detail": "seconds inside no-fly zones",
            })

    summary["distance_flown_m"] = {
        "total": float(sum(m.distance_h for m in motions.values())),
        "per_uav": {u: m.distance_h for u, m in motions.items()},
    }
    images = {u: e["images"] for u, e in uavs.items() if e.get("images") is not None}
    summary["images"] = {
        "total": int(status.images_total[-1]) if status is not None else None,
        "per_uav": images,
    }
    summary["uavs"] = uavs
    summary["violations"] = violations.items
    summary["tolerances"] = {"relative": TOLERANCE_REL, "absolute": dict(TOLERANCE_ABS)}
    for topic_name, field in (("/search/coverage", run.coverage), ("/planner/potential", run.potential)):
        if field is None:
            notes.append(f"no {topic_name} in the recording")
    summary["notes"] = notes
    headline = {
        "final_eta": summary["eta"]["final"],
        "time_to_eta_0.5": summary["eta"]["time_to_0_5_s"],
        "time_to_eta_0.8": summary["eta"]["time_to_0_8_s"],
        "sim_duration_s": duration,
        "real_time_factor": summary["run"]["real_time_factor"],
        "distance_flown_total_m": summary["distance_flown_m"]["total"],
        "violation_count": len(violations.items),
    }
    return _finite({**headline, **summary})


# --- plots ---------------------------------------------------------------------
def _closed(poly: np.ndarray) -> np.ndarray:
    return np.vstack([poly, poly[:1]]) if len(poly) else poly


def _draw_area(ax, area: AreaData | None, zone_labels: bool = True) -> None:
    if area is None:
        return
    if len(area.flight_area):
        fa = _closed(area.flight_area)
        ax.plot(fa[:, 0], fa[:, 1], "k--", lw=1.4, label="flight area")
    first = True
    for zone in area.zones:
        if not len(zone.polygon):
            continue
        pz = _closed(zone.polygon)
        ax.plot(pz[:, 0], pz[:, 1], "-", color=ZONE_COLOR, lw=1.6, label="search zones" if first else None)
        first = False
        if zone_labels:
            c = zone.polygon.mean(axis=0)
            ax.text(c[0], c[1], zone.name, color=ZONE_COLOR, fontsize=11, fontweight="bold", ha="center", va="center")
    for j, nf in enumerate(area.no_fly_zones):
        if len(nf) >= 3:
            ax.add_patch(PolygonPatch(nf, closed=True, fill=False, hatch="//", edgecolor="red", lw=1.2,
                                      label="no-fly zone" if j == 0 else None))


def _hillshade(ax, fig, terrain: Raster) -> None:
    z = terrain.values
    finite = np.isfinite(z)
    if not finite.any():
        return
    vmin, vmax = float(np.nanmin(z)), float(np.nanmax(z))
    if vmax - vmin < 1e-6:
        vmax = vmin + 1.0
    filled = np.where(finite, z, np.nanmean(z))
    cmap = colormaps["gist_earth"]
    ls = LightSource(azdeg=315, altdeg=45)
    # LightSource takes row 0 as the top (north) edge; our rows start in the south.
    rgb = ls.shade(np.flipud(filled), cmap=cmap, vmin=vmin, vmax=vmax, blend_mode="soft",
                   dx=terrain.grid.resolution, dy=terrain.grid.resolution, vert_exag=2.0)
    rgb[..., 3] = np.flipud(finite).astype(float)
    x0, x1, y0, y1 = terrain.grid.extent
    ax.imshow(rgb, origin="upper", extent=(x0, x1, y0, y1), interpolation="bilinear", zorder=0)
    fig.colorbar(ScalarMappable(Normalize(vmin, vmax), cmap), ax=ax, shrink=0.8,
                 label="terrain elevation, map z [m]")


def plot_trajectories(run: RunData, path: Path) -> None:
    fig = Figure(figsize=(9, 8.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    if run.terrain is not None:
        _hillshade(ax, fig, run.terrain)
    _draw_area(ax, run.area)
    colors = colormaps["tab10"]
    xs, ys = [0.0], [0.0]
    for i, uav in enumerate(run.uav_ids):
        tr = run.tracks.get(uav)
        if tr is None or len(tr) == 0:
            continue
        p = tr.position
        d = float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum()) if len(tr) > 1 else 0.0
        color = colors(i % 10)
        ax.plot(p[:, 0], p[:, 1], "-", color=color, lw=1.3, label=f"{uav} ({d / 1000:.2f} km)")
        ax.plot(p[0, 0], p[0, 1], "o", color=color, mec="k", ms=6)
        ax.plot(p[-1, 0], p[-1, 1], "s", color=color, mec="k", ms=6)
        xs.extend(p[:, 0])
        ys.extend(p[:, 1])
    ax.plot(0.0, 0.0, "*", color="yellow", mec="k", ms=16, label="home", zorder=5)
    if run.area is not None and len(run.area.flight_area):
        xs.extend(run.area.flight_area[:, 0])
        ys.extend(run.area.flight_area[:, 1])
    x_lo, x_hi, y_lo, y_hi = min(xs), max(xs), min(ys), max(ys)
    pad = 0.05 * max(x_hi - x_lo, y_hi - y_lo, 10.0)
    ax.set_xlim(x_lo - pad, x_hi + pad)
    ax.set_ylim(y_lo - pad, y_hi + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"UAV trajectories ({run.sim_duration:.0f} s of sim time; o start, \u25a0 end)")
    # below the map, so it never hides a trajectory
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4, fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.savefig(path)


def plot_eta(curves: Sequence[tuple[str, RunData]], path: Path) -> None:
    fig = Figure(figsize=(8, 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    colors = colormaps["tab10"]
    for level in ETA_LEVELS:
        ax.axhline(level, color="0.5", ls=":", lw=1)
    for i, (label, run) in enumerate(curves):
        st = run.status
        if st is None:
            continue
        t = st.t - run.t_start
        ax.plot(t, st.eta, "-", color=colors(i % 10), lw=1.8, label=f"{label} (final \u03b7 = {st.eta[-1]:.3f})")
        for level in ETA_LEVELS:
            tl = time_to_level(st.t, st.eta, level, run.t_start)
            if tl is not None:
                ax.plot(tl, level, "o", color=colors(i % 10), ms=5)
    ax.set_xlabel("mission time [s]")
    ax.set_ylabel("detection probability \u03b7 [-]")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlim(left=0.0)
    ax.set_title("Search effectiveness \u03b7(t) (eq. 4); dots: \u03b7 = 0.5 and 0.8")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no /search/status recorded", ha="center", va="center", transform=ax.transAxes)
    fig.savefig(path)


def _field_panel(fig, ax, field: Raster | None, title: str, cmap: str, area: AreaData | None) -> None:
    if field is None or not np.isfinite(field.values).any():
        ax.text(0.5, 0.5, f"{title}:\nnot recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    values = np.ma.masked_invalid(field.values)
    rows = np.nonzero(np.isfinite(field.values).any(axis=1))[0]
    cols = np.nonzero(np.isfinite(field.values).any(axis=0))[0]
    g = field.grid
    img = ax.imshow(values, origin="lower", extent=g.extent, cmap=cmap, interpolation="nearest")
    ax.set_xlim(g.origin_x + cols[0] * g.resolution, g.origin_x + (cols[-1] + 1) * g.resolution)
    ax.set_ylim(g.origin_y + rows[0] * g.resolution, g.origin_y + (rows[-1] + 1) * g.resolution)
    _draw_area(ax, area, zone_labels=False)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"{title} (t = {field.stamp:.0f} s)")
    fig.colorbar(img, ax=ax, shrink=0.8, label=f"{field.field_name or title} [{field.units or '-'}]")


def plot_fields(run: RunData, path: Path) -> None:
    fig = Figure(figsize=(13, 5.8), dpi=DPI, layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    _field_panel(fig, ax1, run.coverage, "final coverage", "viridis", run.area)
    if run.potential is not None:
        _field_panel(fig, ax2, run.potential, "final HEDAC potential u", "magma", run.area)
    else:
        _field_panel(fig, ax2, run.undetected, "final undetected density m", "magma", run.area)
    # Outlines crowd small panels: one legend is enough.
    handles, labels = ax1.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.savefig(path)


def plot_motion(uav: str, m: Motion, lim: UavLimits | None, h_min: float | None, goal: float | None,
                path: Path, t0: float = 0.0) -> None:
    fig = Figure(figsize=(11, 11), dpi=DPI, layout="constrained")
    axes = fig.subplots(5, 1, sharex=True)

    def limit(ax, value, label, color="red"):
        if value is not None and math.isfinite(value):
            ax.axhline(value, color=color, ls="--", lw=1.2, label=label)

    ax = axes[0]
    ax.plot(m.t_v - t0, m.v_h, lw=1, label="horizontal speed")
    limit(ax, lim.horizontal_speed_max if lim else None, "$v_{h,max}$")
    ax.set_ylabel("$v_h$ [m/s]")
    ax = axes[1]
    ax.plot(m.t_v - t0, m.v_z, lw=1, color="tab:green", label="vertical speed")
    limit(ax, lim.vertical_speed_max if lim else None, "$v_{v,max}$")
    limit(ax, lim.vertical_speed_min if lim else None, "$v_{v,min}$", "purple")
    ax.set_ylabel("$v_v$ [m/s]")
    ax = axes[2]
    ax.plot(m.t_a - t0, m.a_h, lw=1, color="tab:orange", label="$d|v_h|/dt$")
    limit(ax, lim.horizontal_accel_max if lim else None, "$a_{h,max}$")
    limit(ax, lim.horizontal_accel_min if lim else None, "$a_{h,min}$", "purple")
    ax.set_ylabel("$a_h$ [m/s$^2$]")
    ax = axes[3]
    ax.plot(m.t_a - t0, m.a_z, lw=1, color="tab:brown", label="vertical acceleration")
    limit(ax, lim.vertical_accel_max if lim else None, "$a_{v,max}$")
    limit(ax, lim.vertical_accel_min if lim else None, "$a_{v,min}$", "purple")
    ax.set_ylabel("$a_v$ [m/s$^2$]")
    ax = axes[4]
    if m.height is not None:
        ax.plot(m.t - t0, m.height, lw=1.2, color="tab:blue", label="height above terrain")
    else:
        ax.text(0.5, 0.5, "no terrain recorded", ha="center", va="center", transform=ax.transAxes)
    limit(ax, h_min, "$h_{min}$")
    limit(ax, goal, "goal height", "green")
    ax.set_ylabel("$h$ [m]")
    ax.set_xlabel("mission time [s]")
    # A constant signal would otherwise be drawn as magnified rounding noise.
    for ax, span in zip(axes, (1.0, 1.0, 0.5, 0.5, 5.0)):
        lo, hi = ax.get_ylim()
        if hi - lo < span:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    axes[0].set_ylim(bottom=0.0)
    title = f"{uav}" + (f" ({lim.name})" if lim else "") + ": motion from odometry finite differences"
    fig.suptitle(title)
    fig.savefig(path)


# --- entry points --------------------------------------------------------------
def _label(path: Path) -> str:
    return path.parent.name if path.stem in _GENERIC_STEMS and path.parent.name else path.stem


def summary_line(summary: dict) -> str:
    """The summary's headline figures in one line (n/a where a level was not reached)."""
    def fmt(value: float | None, unit: str = "") -> str:
        return "n/a" if value is None else f"{value:.3f}{unit}"

    return (f"final eta {fmt(summary.get('final_eta'))}, t(eta=0.5) {fmt(summary.get('time_to_eta_0.5'), ' s')}, "
            f"t(eta=0.8) {fmt(summary.get('time_to_eta_0.8'), ' s')}, "
            f"{summary.get('violation_count', 0)} limit violation(s)")


def sensing_summary(mcap_path: str | Path, run: RunData) -> dict[str, Any] | None:
    """The coverage model's assumptions as the run recorded them (MCAP metadata
    ``sensing_model``, values JSON) and the nadir GSD the captures met (/search/status),
    against the recall table's range; None for a recording without that record."""
    record = metadata_record(mcap_path, "sensing_model")
    if record is None:
        return None
    out: dict[str, Any] = {}
    for key, value in record.items():
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    gsd: dict[str, Any] = {}
    table_max = (out.get("recall_table_gsd_cm") or [None, None])[1]
    for uav, series in (run.status.uavs.items() if run.status else []):
        g = series.gsd[np.isfinite(series.gsd)]
        gsd[uav] = {
            "mean": float(g.mean()) if g.size else None, "max": float(g.max()) if g.size else None,
            "fraction_beyond_table": float(np.mean(g > table_max)) if g.size and table_max is not None else None,
        }
    out["capture_nadir_gsd_cm"] = gsd
    return _finite(out)


def write_report(
    mcap_path: str | Path,
    out_dir: str | Path,
    uav_presets: dict[str, str],
    wall_time_s: float | None = None,
    compare_with: list[Path] | None = None,
    labels: list[str] | None = None,
    goal_heights: dict[str, float] | None = None,
    min_heights: dict[str, float] | None = None,
) -> dict:
    """Write ``out_dir/summary.json`` and the PNG plots for one run; return the summary.

    ``uav_presets`` maps UAV ids to Table 2 preset names (key ``"*"``: every other UAV).
    ``labels`` names the run and then each ``compare_with`` run in eta.png.
    ``goal_heights`` / ``min_heights`` map UAV ids (or ``"*"``) to the MPC goal height and
    the minimum height above terrain [m]. Goal heights left as None are read from the
    ``mission.yaml`` beside the MCAP when there is one; the minimum comes from the recording
    (:func:`recorded_min_height`: the controller's status, else /search/area), never from YAML.
    """
    mcap_path = Path(mcap_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(mcap_path)
    limits: dict[str, UavLimits] = {}
    for uav in run.uav_ids:
        preset = uav_presets.get(uav, uav_presets.get("*"))
        if preset:
            limits[uav] = uav_limits(preset)
    beside = mcap_path.parent / "mission.yaml"
    if goal_heights is None and beside.is_file():
        _, goal_heights = read_mission_yaml(beside)
    goal_heights = dict(goal_heights or {})
    min_heights = dict(min_heights or {})
    summary = summarize(run, limits, wall_time_s, goal_heights, min_heights)
    summary["recording_losses"] = recording_losses(mcap_path)
    summary["sensing_model"] = sensing_summary(mcap_path, run)
    summary["link"] = link_summary(mission_events(mcap_path))
    detection = detection_report(mcap_path, run, out)
    if detection is not None:
        summary["detection"] = detection

    others = [Path(p) for p in (compare_with or [])]
    if labels is not None and len(labels) != 1 + len(others):
        raise ValueError(f"{len(labels)} labels for {1 + len(others)} runs (the run itself, then each compared run)")
    names = list(labels) if labels is not None else [_label(mcap_path)] + [_label(p) for p in others]
    curves = [(names[0], run)]
    comparison = []
    for name, other_path in zip(names[1:], others):
        other = load_run(other_path)
        curves.append((name, other))
        st = other.status
        comparison.append({
            "label": name, "mcap": str(other_path),
            "final_eta": float(st.eta[-1]) if st else None,
            **{f"time_to_{str(level).replace('.', '_')}_s":
               (time_to_level(st.t, st.eta, level, other.t_start) if st else None) for level in ETA_LEVELS},
        })
    if comparison:
        summary["comparison"] = _finite([{"label": names[0], "mcap": str(mcap_path),
                                          "final_eta": summary["eta"]["final"],
                                          "time_to_0_5_s": summary["eta"]["time_to_0_5_s"],
                                          "time_to_0_8_s": summary["eta"]["time_to_0_8_s"]}] + comparison)

    plot_trajectories(run, out / "trajectories.png")
    plot_eta(curves, out / "eta.png")
    plot_fields(run, out / "fields.png")
    for uav in run.uav_ids:
        track = run.tracks.get(uav)
        if track is None or len(track) < 3:
            continue
        h_min = _per_uav(min_heights, uav, recorded_min_height(run, uav))
        plot_motion(uav, motion(track, run.terrain), limits.get(uav), h_min,
                    _per_uav(goal_heights, uav), out / f"motion_{uav}.png", run.t_start)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _find_key(obj: Any, key: str) -> Any:
    """First value of ``key`` anywhere in a nested YAML document (depth first)."""
    if isinstance(obj, dict):
        if key in obj:
            return obj[key]
        children = obj.values()
    elif isinstance(obj, list):
        children = obj
    else:
        return None
    for child in children:
        found = _find_key(child, key)
        if found is not None:
            return found
    return None


def read_mission_yaml(path: Path) -> tuple[dict[str, str], dict[str, float]]:
    """UAV presets and goal heights from a mission.yaml (the flight limits come from the
    recording: :func:`recorded_min_height`).

    The ``uavs`` list ({id, preset, camera, goal_height?}) may sit at the top level or under
    ``mission:`` (the harness's resolved file).
    """
    doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    section = doc.get("mission") if isinstance(doc.get("mission"), dict) and "uavs" not in doc else doc
    uavs = section.get("uavs")
    if not isinstance(uavs, list):
        raise ValueError(f"{path}: expected a 'uavs' list of {{id, preset, camera}} (top level or under 'mission')")
    presets: dict[str, str] = {}
    goals: dict[str, float] = {}
    for entry in uavs:
        if not isinstance(entry, dict) or "id" not in entry:
            raise ValueError(f"{path}: every 'uavs' entry needs an 'id', got {entry!r}")
        uav = str(entry["id"])
        if entry.get("preset"):
            presets[uav] = str(entry["preset"])
        if entry.get("goal_height") is not None:
            goals[uav] = float(entry["goal_height"])
    # A shared goal height elsewhere (e.g. a controller's parameters) applies to the rest.
    shared = _find_key({k: v for k, v in doc.items() if k != "uavs" and v is not section}, "goal_height")
    if shared is None and section is not doc:
        shared = _find_key({k: v for k, v in section.items() if k != "uavs"}, "goal_height")
    if shared is not None:
        goals["*"] = float(shared)
    return presets, goals


def _parse_pairs(items: list[str], what: str, convert) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            key, value = "*", item  # a bare value applies to every UAV
        if not key or not value:
            raise ValueError(f"bad {what} {item!r}: use UAV=VALUE")
        out[key] = convert(value)
    return out


def _resolve_mcap(target: Path) -> tuple[Path, Path]:
    """(mcap file, run dir) for a run directory or an .mcap path."""
    if target.is_dir():
        found = sorted(target.glob("*.mcap"))
        if len(found) != 1:
            raise ValueError(f"{target}: expected exactly one .mcap file, found {[p.name for p in found]}")
        return found[0], target
    if not target.is_file():
        raise FileNotFoundError(f"{target}: no such run directory or MCAP file")
    return target, target.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mission_report", description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="run directory (with one .mcap, optionally mission.yaml) or .mcap file")
    parser.add_argument("--out", type=Path, help="output directory (default: <run dir>/report)")
    parser.add_argument("--compare", type=Path, nargs="*", default=[], help="other runs' MCAPs for eta.png")
    parser.add_argument("--labels", nargs="*", help="labels: this run, then each --compare run")
    parser.add_argument("--uav-preset", nargs="*", default=[], metavar="UAV=PRESET",
                        help="Table 2 preset per UAV, e.g. uav0=matrice_210_v2 (a bare name: every UAV)")
    parser.add_argument("--goal-height", nargs="*", default=[], metavar="UAV=METRES",
                        help="MPC goal height per UAV (a bare number: every UAV)")
    parser.add_argument("--wall-time", type=float, help="wall-clock duration of the run [s] (real-time factor)")
    parser.add_argument("--recall", type=Path, metavar="OTHER.csv",
                        help="what-if: eta(t) of the recorded captures under this recall table, beside the recorded "
                             "one (eta_whatif.png, whatif.json), without flying again")
    args = parser.parse_args(argv)
    try:
        mcap_path, run_dir = _resolve_mcap(args.run)
        if args.recall is not None:
            from sar_mission.whatif import what_if

            out = args.out or run_dir / "report"
            result = what_if(mcap_path, run_dir, args.recall, out)
            diff = result["max_abs_diff_recorded_table"]
            print(f"mission_report: {out / 'eta_whatif.png'}: {result['captures']} captures, final eta "
                  f"{result['final_eta_recorded']:.4f} recorded, {result['final_eta_whatif']:.4f} with {args.recall.name}"
                  f" (the recorded table recomputed: max |diff| {'n/a' if diff is None else f'{diff:.3g}'})")
            return 0
        presets: dict[str, str] = {}
        goals: dict[str, float] = {}
        mission_yaml = run_dir / "mission.yaml"
        if mission_yaml.is_file():
            presets, goals = read_mission_yaml(mission_yaml)
        presets.update(_parse_pairs(args.uav_preset, "--uav-preset", str))
        goals.update(_parse_pairs(args.goal_height, "--goal-height", float))
        compare = [_resolve_mcap(p)[0] for p in args.compare]
        out = args.out or run_dir / "report"
        summary = write_report(mcap_path, out, presets, args.wall_time, compare, args.labels, goals)
    except (FileNotFoundError, ValueError, KeyError) as err:
        print(f"mission_report: error: {err}", file=sys.stderr)
        return 2
    print(f"mission_report: {out / 'summary.json'}: {summary_line(summary)}")
    for v in summary["violations"]:
        print(f"  violation: {v['uav']} {v['quantity']} {v['value']} beyond {v['bound']} limit {v['limit']}"
              f" (worst at t = {v['time_s']} s, first at t = {v['first_time_s']} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())


# --------------------------------------------------------------------------- detections (Figure 14)
DETECTION_MATCH_RADIUS_M = 3.0  # a detection is a person when its ground point is this close (horizontally)


def truth_at(data: DetectionData, t: float) -> np.ndarray:
    """(n, 3) people positions at ``t``: linear between the bracketing ground-truth samples
    (the sim re-publishes them while people walk), held before the first and after the last."""
    k = int(np.searchsorted(data.truth_t, t, side="right"))
    if k == 0:
        return data.truth[0]
    if k >= len(data.truth_t):
        return data.truth[-1]
    a, b = data.truth[k - 1], data.truth[k]
    if a.shape != b.shape:
        return a
    w = (t - data.truth_t[k - 1]) / (data.truth_t[k] - data.truth_t[k - 1])
    return a + w * (b - a)


def _in_view(data: DetectionData) -> np.ndarray:
    """People inside the FOV of at least one recorded capture (pinhole, terrain occlusion ignored)."""
    from coverage_tracker.sensing import rotation_from_quaternion

    seen = np.zeros(data.people, dtype=bool)
    for cap in data.captures:
        pts = truth_at(data, cap.t)
        if len(pts) != data.people:
            continue
        local = (pts - cap.position) @ rotation_from_quaternion(cap.quaternion)
        z = local[:, 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            inside = (z > 0) & (np.abs(local[:, 0] / z) <= math.tan(cap.horizontal_fov / 2)) \
                & (np.abs(local[:, 1] / z) <= math.tan(cap.vertical_fov / 2))
        seen |= inside
    return seen


def detection_evaluation(data: DetectionData, status_t: np.ndarray | None = None,
                         status_eta: np.ndarray | None = None, t0: float = 0.0,
                         radius: float = DETECTION_MATCH_RADIUS_M) -> dict:
    """Figure 14's numbers: each person's first detection, the detected fraction over time,
    precision, recall and the confusion counts.

    A georeferenced detection matches the nearest person (ground truth at the image's
    stamp) within ``radius`` metres horizontally. People = every ground-truth pose (the
    zone people and the operators at home). Counts: ``tp`` people detected at least once,
    ``fn`` people never detected, ``fp`` detections matching nobody; precision = matched
    detections / georeferenced detections, recall = tp / people. Times are from ``t0``.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"match radius must be positive, got {radius}")
    n = data.people
    valid = np.isfinite(data.det_position).all(axis=1)
    matched_person = np.full(len(data.det_t), -1, dtype=int)
    match_distance = np.full(len(data.det_t), np.nan)
    if n:
        for i in np.nonzero(valid)[0]:
            pts = truth_at(data, float(data.det_t[i]))
            d = np.hypot(pts[:, 0] - data.det_position[i, 0], pts[:, 1] - data.det_position[i, 1])
            j = int(np.argmin(d))
            if d[j] <= radius:
                matched_person[i], match_distance[i] = j, float(d[j])
    first: dict[int, int] = {}
    for i in np.argsort(data.det_t, kind="stable"):
        j = int(matched_person[i])
        if j >= 0 and j not in first:
            first[j] = int(i)
    firsts = sorted(({"person": j, "t_s": float(data.det_t[i] - t0), "uav": data.det_uav[i],
                      "x_m": float(data.det_position[i, 0]), "y_m": float(data.det_position[i, 1]),
                      "distance_m": float(match_distance[i]), "score": float(data.det_score[i])}
                     for j, i in first.items()), key=lambda r: (r["t_s"], r["person"]))
    matched = int((matched_person >= 0).sum())
    georef = int(valid.sum())
    seen = _in_view(data) if n else np.zeros(0, dtype=bool)
    detected = np.zeros(n, dtype=bool)
    detected[list(first)] = True
    times = np.array([f["t_s"] for f in firsts])
    fraction = (np.arange(1, len(times) + 1) / n) if n else np.zeros(0)
    out = {
        "match_radius_m": radius,
        "people": n,
        "people_in_view": int(seen.sum()),
        "images": dict(data.images),
        "detections_total": int(len(data.det_t)),
        "detections_georeferenced": georef,
        "detections_matched": matched,
        "tp": int(detected.sum()),
        "fp": georef - matched,
        "fn": int(n - detected.sum()),
        "fn_in_view": int((seen & ~detected).sum()),
        "precision": matched / georef if georef else None,
        "recall": float(detected.sum()) / n if n else None,
        "recall_in_view": float((seen & detected).sum()) / int(seen.sum()) if seen.sum() else None,
        "final_detected_fraction": float(detected.sum()) / n if n else None,
        "first_detections": firsts,
        "detected_fraction": {"t_s": times.tolist(), "fraction": fraction.tolist()},
    }
    if status_t is not None and status_eta is not None and len(status_t):
        st = np.asarray(status_t, dtype=float) - t0
        eta = np.asarray(status_eta, dtype=float)
        out["final_eta"] = float(eta[-1])
        out["eta_at_first_detections"] = [float(np.interp(t, st, eta)) for t in times]
    return _finite(out)


def plot_figure14(evaluation: dict, status_t: np.ndarray | None, status_eta: np.ndarray | None, t0: float,
                  t_end: float, path: Path) -> Figure:
    """Figure 14: predicted eta(t) and the fraction of people detected, on the same axes (saved to
    ``path``; the figure is returned so that what it shows can be checked)."""
    fig = Figure(figsize=(8, 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    if status_t is not None and len(status_t):
        ax.plot(np.asarray(status_t) - t0, status_eta, "-", color="tab:blue", lw=1.8,
                label="predicted \u03b7(t) (eq. 4)")
    times = np.asarray(evaluation["detected_fraction"]["t_s"], dtype=float)
    frac = np.asarray(evaluation["detected_fraction"]["fraction"], dtype=float)
    span = max(float(t_end - t0), float(times.max()) if times.size else 0.0)
    ax.step(np.concatenate(([0.0], times, [span])), np.concatenate(([0.0], frac, [frac[-1] if frac.size else 0.0])),
            where="post", color="tab:red", lw=1.8,
            label=f"people detected by YOLO ({evaluation['tp']} of {evaluation['people']})")
    if times.size:
        ax.plot(times, frac, "o", color="tab:red", ms=5, label="first detection of a person")
    precision = evaluation.get("precision")
    ax.set_title(f"Figure 14: \u03b7(t) and detected fraction (match within {evaluation['match_radius_m']:g} m; "
                 f"precision {precision:.2f})" if precision is not None else
                 f"Figure 14: \u03b7(t) and detected fraction (match within {evaluation['match_radius_m']:g} m)",
                 fontsize=10)
    ax.set_xlabel("mission time [s]")
    ax.set_ylabel("\u03b7 / fraction of people detected [-]")
    top = max(0.05, float(np.nanmax(np.asarray(status_eta, dtype=float))) if status_eta is not None and len(status_eta)
              else 0.0, float(frac.max()) if frac.size else 0.0)
    ax.set_ylim(0.0, min(1.02, 1.15 * top))
    ax.set_xlim(0.0, span if span > 0 else 1.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    fig.savefig(path)
    return fig


def detection_report(mcap_path: Path, run: RunData, out: Path,
                     radius: float = DETECTION_MATCH_RADIUS_M) -> dict | None:
    """``summary["detection"]`` and figure14.png when the MCAP holds detections (else None)."""
    from sar_common.names import PEOPLE_GROUND_TRUTH
    from sar_mission.mcap_data import load_detections

    data = load_detections(mcap_path)
    if data is None:
        return None
    st = run.status
    if not data.truth:
        return {"note": f"detections recorded but no {PEOPLE_GROUND_TRUTH} ground truth: nothing to match",
                "images": dict(data.images), "detections_total": int(len(data.det_t))}
    evaluation = detection_evaluation(data, st.t if st else None, st.eta if st else None, run.t_start, radius)
    plot_figure14(evaluation, st.t if st else None, st.eta if st else None, run.t_start, run.t_end,
                  out / "figure14.png")
    return evaluation
