"""Mission report, summary: the figures of one run's ``summary.json`` (pure: no rclpy).

Every number is recomputed from the recording (odometry, terrain, search status), not
taken from the nodes' own bookkeeping, so the report is an independent check of a run.
Motion figures come from finite differences of the odometry positions: velocities on
the midpoints of consecutive samples, accelerations on the midpoints of those.
Horizontal acceleration is the rate of change of horizontal speed, ``d|v_h|/dt`` (the
quantity Table 2's ``a_h`` limits bound: positive speeding up, negative braking), taken
where the UAV moves at 0.5 m/s or more and checked with an allowance for the chord
error in turns (:func:`speed_change_allowance`); the magnitude of the horizontal
acceleration vector (centripetal part included) is reported beside it. Heights above
terrain are odometry z minus the bilinearly sampled ``/terrain/elevation``
(:mod:`sar_mission.report_metrics`).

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
                max_outside_flight_area_m, controller {solves, fallbacks, take_off_steps,
                guard_interventions, take_off_interventions (those of the take-off's steps),
                solver_status, solve_time_ms {mean, p95, max}} (keys present only if published)
    violations: [{uav, quantity, bound, value, limit, time_s, first_time_s, samples}]  (empty when
                all good; value/time_s: the worst sample, first_time_s: the first one beyond)
    tolerances: the margins applied before a value counts as a violation
    comparison: [{label, mcap, final_eta, time_to_0_5_s, time_to_0_8_s}]   (with compare_with)
    notes:      strings (missing presets, topics absent from the recording)
    sensing_model: (MCAP metadata ``sensing_model``, written by run_mission) recall_table,
                recall_table_sha256, recall_table_reason, recall_table_gsd_cm [min, max],
                coverage_model, detector_in_loop, recall_table_measured_with (the detector settings
                the table records, null if it does not), detector_settings {uav: {confidence, iou,
                tile_size, min_overlap, inference_gsd_cm}} (null without a detector in the loop),
                nadir_gsd_cm_min_goal {uav: [min, goal]},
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

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from sar_common.presets import UavLimits
from sar_mission.mcap_data import AreaData, RunData, Track, metadata_record
from sar_mission.report_metrics import (Motion, eta_figures, json_safe, motion, nan_max, nan_mean, nan_min, per_uav,
                                        recorded_min_height, speed_change_allowance)

# A value counts as a violation only beyond limit +/- max(REL * |limit|, ABS):
# finite differences of a correctly limited trajectory land on the limit to rounding.
TOLERANCE_REL = 0.01
TOLERANCE_ABS = {"speed": 0.05, "accel": 0.05, "height": 0.1, "altitude": 0.1}


def _tol(limit: float, kind: str) -> float:
    return max(TOLERANCE_REL * abs(limit), TOLERANCE_ABS[kind])


class Violations:
    """The limit violations found so far (``items``: summary.json's ``violations``)."""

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
    """The last figures ``uav``'s controller/status published (only the keys it published)."""
    series = run.controllers.get(uav)
    if series is None:
        return None
    out: dict[str, Any] = {}
    for key in ("solves", "fallbacks", "take_off_steps", "guard_interventions", "take_off_interventions"):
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


def _range(values: np.ndarray, lim: UavLimits | None, quantity: str) -> dict[str, float | None]:
    """The extremes of ``values`` beside the preset's ``<quantity>_min`` / ``_max`` limits."""
    return {"min": nan_min(values), "max": nan_max(values),
            "limit_min": getattr(lim, f"{quantity}_min") if lim else None,
            "limit_max": getattr(lim, f"{quantity}_max") if lim else None}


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
    summary["eta"] = eta_figures(status, t0)
    if run.terrain is None:
        notes.append("no /terrain/elevation in the recording: heights above terrain unavailable")

    violations = Violations()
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
            entry["eta_contribution"] = nan_max(last.eta_contribution[-1:])
            entry["distance_flown_status_m"] = nan_max(last.distance_flown[-1:])
        if track is None or len(track) < 2:
            notes.append(f"{uav}: fewer than two odometry samples, motion not analysed")
            entry["odometry_samples"] = 0 if track is None else len(track)
            entry["controller"] = _controller_summary(run, uav)
            uavs[uav] = entry
            continue
        m = motion(track, run.terrain)
        motions[uav] = m
        g = per_uav(goal_heights, uav)
        h_min = per_uav(min_heights, uav, recorded_min_height(run, uav))
        h_mean = nan_mean(m.height)
        entry.update({
            "odometry_samples": len(track),
            "distance_flown_m": m.distance_h,
            "distance_flown_3d_m": m.distance_3d,
            "horizontal_speed_m_s": {"max": nan_max(m.v_h), "limit_max": lim.horizontal_speed_max if lim else None},
            "vertical_speed_m_s": _range(m.v_z, lim, "vertical_speed"),
            "horizontal_accel_m_s2": _range(m.a_h, lim, "horizontal_accel"),
            "horizontal_accel_magnitude_m_s2": {"max": nan_max(m.a_h_vec)},
            "vertical_accel_m_s2": _range(m.a_z, lim, "vertical_accel"),
            "turn_rate_rad_s": {
                "max": nan_max(np.abs(m.turn_rate)), "limit_max": lim.yaw_rate_max if lim else None,
            },
            "height_above_terrain_m": {
                "min": nan_min(m.height), "mean": h_mean, "limit_min": h_min, "goal": g,
                # the GSD, and so the recall the coverage model credits, follow the height actually flown
                "mean_minus_goal": h_mean - g if g is not None and h_mean is not None else None,
            },
            "altitude_m": {"max": nan_max(track.position[:, 2]), "limit_max": max_alt},
        })
        no_fly, outside = _geofence(track, run.area)
        entry["no_fly_time_s"] = no_fly
        entry["max_outside_flight_area_m"] = outside
        entry["controller"] = _controller_summary(run, uav)
        uavs[uav] = entry

        if lim is not None:
            allow = speed_change_allowance(m, lim)  # the chord error of d|v_h|/dt in turns
            for quantity, t, values, bounds, kind, allowance in (
                    ("horizontal_speed", m.t_v, m.v_h, ("max",), "speed", 0.0),
                    ("vertical_speed", m.t_v, m.v_z, ("max", "min"), "speed", 0.0),
                    ("horizontal_accel", m.t_a, m.a_h, ("max", "min"), "accel", allow),
                    ("vertical_accel", m.t_a, m.a_z, ("max", "min"), "accel", 0.0)):
                for bound in bounds:
                    violations.check(uav, quantity, t, values, getattr(lim, f"{quantity}_{bound}"), bound, kind,
                                     allowance)
        if m.height is not None and not np.isfinite(m.height).any():
            notes.append(f"{uav}: never over recorded terrain, height above terrain unknown")
        elif h_min is not None and m.height is not None:
            # The take-off climb is not a violation: check from the first time at h_min on.
            reached = np.nonzero(m.height >= h_min - _tol(h_min, "height"))[0]
            if reached.size == 0:
                violations.items.append({
                    "uav": uav, "quantity": "height_above_terrain", "bound": "min",
                    "value": nan_max(m.height), "limit": h_min, "time_s": None,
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
    return json_safe({**headline, **summary})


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
    return json_safe(out)
