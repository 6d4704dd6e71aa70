"""What-if from a recording: eta(t) of a flown search under another sensing model (no rclpy).

The recorded captures (where each camera was, its orientation and intrinsics) are put
through the coverage model again (:func:`coverage_tracker.sensing.sense` and
:class:`coverage_tracker.coverage.CoverageState`, the code the coverage node runs), over the
recorded terrain and prior, with the coverage node's recorded parameters, in the order the
node processed them (per UAV by sequence; between UAVs by stamp, then UAV id). Only the
recall table changes: with the run's own table it gives the recorded eta at every capture
exactly, which is what makes a different table's curve comparable.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from coverage_tracker.coverage import CoverageState
from coverage_tracker.recall import RecallTable
from coverage_tracker.sensing import camera_spec_from, sense
from sar_common import names
from sar_common.presets import camera_spec
from sar_mission.mcap_data import _ensure_types, _raster, _stamp

_CAPTURE = re.compile(r"^/([A-Za-z_][A-Za-z0-9_]*)/" + re.escape(names.CAMERA_CAPTURE) + "$")
COVERAGE_DEFAULTS = {"occlusion": True, "ray_step": 0.0, "clearance": 0.05, "recall_table": ""}


@dataclass
class RecordedCapture:
    uav: str
    sequence: int
    t: float
    frame_id: str
    position: np.ndarray      # (3,) ENU optical-frame origin
    quaternion: np.ndarray    # (4,) x, y, z, w
    horizontal_fov: float
    vertical_fov: float
    image_width: int
    image_height: int
    camera_model: str


@dataclass
class RecordedSearch:
    grid: Any                  # GridSpec of the prior (the coverage grid)
    prior: np.ndarray
    elevation: np.ndarray      # on the prior's grid
    captures: list[RecordedCapture]
    status_images: np.ndarray  # images_total of each recorded /search/status
    status_eta: np.ndarray
    status_t: np.ndarray


def load_search(mcap_path: str | Path) -> RecordedSearch:
    """Terrain, prior, captures and search status of a recorded run."""
    path = Path(mcap_path)
    terrain = prior = None
    captures: list[RecordedCapture] = []
    status: list[tuple[float, int, float]] = []
    with AnyReader([path]) as reader:
        _ensure_types(reader)
        wanted = [c for c in reader.connections if c.topic in (names.TERRAIN_ELEVATION, names.PRIOR_DENSITY,
                                                                names.SEARCH_STATUS) or _CAPTURE.match(c.topic)]
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == names.TERRAIN_ELEVATION and terrain is None:
                terrain = _raster(msg)
            elif conn.topic == names.PRIOR_DENSITY and prior is None:
                prior = _raster(msg)
            elif conn.topic == names.SEARCH_STATUS:
                status.append((_stamp(msg.header), int(msg.images_total), float(msg.eta)))
            elif conn.topic != names.SEARCH_STATUS and _CAPTURE.match(conn.topic):
                p, o = msg.camera_pose.position, msg.camera_pose.orientation
                captures.append(RecordedCapture(
                    _CAPTURE.match(conn.topic).group(1), int(msg.sequence), _stamp(msg.header),
                    str(msg.header.frame_id), np.array([p.x, p.y, p.z], dtype=float),
                    np.array([o.x, o.y, o.z, o.w], dtype=float), float(msg.horizontal_fov),
                    float(msg.vertical_fov), int(msg.image_width), int(msg.image_height), str(msg.camera_model)))
    if terrain is None or prior is None:
        raise ValueError(f"{path}: the recording has no {names.TERRAIN_ELEVATION} or {names.PRIOR_DENSITY}")
    if not captures:
        raise ValueError(f"{path}: the recording has no camera captures")
    grid = prior.grid
    elevation = terrain.values
    if terrain.grid != grid:  # as the coverage node: the DEM brought onto the prior's grid
        x, y = grid.meshgrid()
        elevation = np.where(terrain.grid.contains(x, y), terrain.grid.sample_bilinear(terrain.values, x, y), np.nan)
    # the node's order: each UAV's sequence once (a repaired duplicate is ignored), by stamp
    unique = {(c.uav, c.sequence): c for c in reversed(captures)}
    ordered = sorted(unique.values(), key=lambda c: (c.t, c.uav, c.sequence))
    s = np.array(status, dtype=float).reshape(-1, 3)
    return RecordedSearch(grid, prior.values, elevation, ordered, s[:, 1].astype(int), s[:, 2], s[:, 0])


def coverage_parameters(run_dir: Path) -> dict[str, Any]:
    """The coverage node's parameters the run used (params/coverage_node.yaml), else its defaults."""
    params = dict(COVERAGE_DEFAULTS)
    path = run_dir / "params" / "coverage_node.yaml"
    if path.is_file():
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle) or {}
        entry = next((v["ros__parameters"] for v in data.values() if isinstance(v, dict) and "ros__parameters" in v), {})
        params.update({k: entry[k] for k in COVERAGE_DEFAULTS if k in entry})
    return params


def _camera(c: RecordedCapture):
    if c.horizontal_fov > 0 and c.vertical_fov > 0 and c.image_width > 0 and c.image_height > 0:
        return camera_spec_from(c.horizontal_fov, c.vertical_fov, c.image_width, c.image_height,
                                c.camera_model or "capture")
    return camera_spec(c.camera_model)


def recompute_eta(search: RecordedSearch, recall: RecallTable, params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(stamp, eta after it) of every capture under ``recall``, the rest as recorded."""
    state = CoverageState(search.grid, search.prior)
    ray_step = None if float(params["ray_step"]) == 0.0 else float(params["ray_step"])
    t, eta = [], []
    for c in search.captures:
        if c.frame_id not in ("", names.MAP_FRAME) or not (np.all(np.isfinite(c.position))
                                                            and np.all(np.isfinite(c.quaternion))):
            state.count_rejected(c.uav)  # as the node: counted, no coverage
        else:
            result = sense(search.grid, search.elevation, c.position, 0.0, _camera(c), recall,
                           orientation=c.quaternion, occlusion=bool(params["occlusion"]), ray_step=ray_step,
                           clearance=float(params["clearance"]))
            state.add_image(c.uav, result.rows, result.cols, result.p, stamp=c.t)
        t.append(c.t)
        eta.append(state.eta())
    return np.array(t), np.array(eta)


def recorded_eta_per_capture(search: RecordedSearch) -> np.ndarray:
    """The recorded eta after the k-th capture (the last status with images_total == k); NaN if none."""
    out = np.full(len(search.captures), math.nan)
    for k in range(1, len(search.captures) + 1):
        rows = np.flatnonzero(search.status_images == k)
        if rows.size:
            out[k - 1] = search.status_eta[rows[-1]]
    return out


def what_if(mcap_path: Path, run_dir: Path, recall_csv: Path, out: Path) -> dict[str, Any]:
    """Recompute eta(t) for ``recall_csv``, plot it beside the recorded one, write ``whatif.json``."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    search = load_search(mcap_path)
    params = coverage_parameters(run_dir)
    flown = RecallTable.load(params["recall_table"] or None)
    other = RecallTable.load(recall_csv)
    recorded = recorded_eta_per_capture(search)
    t, eta_flown = recompute_eta(search, flown, params)
    _, eta_other = recompute_eta(search, other, params)
    compared = np.isfinite(recorded)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(search.status_t, search.status_eta, label=f"recorded ({Path(flown.source).name})", color="black")
    ax.plot(t, eta_other, label=f"what-if ({recall_csv.name})", color="tab:red", linestyle="--")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("eta")
    ax.set_title("eta(t): the same flight under another sensing model")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "eta_whatif.png", dpi=120)
    plt.close(fig)
    result = {
        "recorded_recall_table": str(flown.source),
        "whatif_recall_table": str(recall_csv),
        "captures": len(search.captures),
        "final_eta_recorded": float(search.status_eta[-1]) if search.status_eta.size else None,
        "final_eta_whatif": float(eta_other[-1]),
        # the run's own table through the same code: 0 means the recomputation is the node's
        "max_abs_diff_recorded_table": float(np.max(np.abs(eta_flown[compared] - recorded[compared])))
        if compared.any() else None,
        "t": t.tolist(),
        "eta_whatif": eta_other.tolist(),
        "eta_recorded": [None if not math.isfinite(v) else float(v) for v in recorded],
    }
    with open(out / "whatif.json", "w", encoding="utf-8") as handle:
        json.dump(result, handle, indent=1)
    return result
