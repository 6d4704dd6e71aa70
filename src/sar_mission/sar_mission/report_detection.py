"""Mission report, detections (Figure 14's numbers): the recorded detections matched to the
people's ground truth (pure: no rclpy)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sar_mission.mcap_data import DetectionData, RunData
from sar_mission.report_metrics import json_safe
from sar_mission.report_plots import plot_figure14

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
    return json_safe(out)


def detection_report(mcap_path: Path, run: RunData, out: Path,
                     radius: float = DETECTION_MATCH_RADIUS_M) -> dict | None:
    """``summary["detection"]`` and figure14.png when the MCAP holds detections (else None)."""
    from sar_common.names import PEOPLE_GROUND_TRUTH
    from sar_mission.mcap_data import DETECTIONS_TYPE, load_detections

    if DETECTIONS_TYPE not in run.topics.values():
        return None  # no detector ran: spare the second pass over the recording (half a second)
    data = load_detections(mcap_path)
    if data is None:
        return None
    if not data.truth:
        return {"note": f"detections recorded but no {PEOPLE_GROUND_TRUTH} ground truth: nothing to match",
                "images": dict(data.images), "detections_total": int(len(data.det_t))}
    status_t, status_eta = (run.status.t, run.status.eta) if run.status else (None, None)
    evaluation = detection_evaluation(data, status_t, status_eta, run.t_start, radius)
    plot_figure14(evaluation, status_t, status_eta, run.t_start, run.t_end, out / "figure14.png")
    return evaluation
