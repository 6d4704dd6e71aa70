"""Mission report: ``summary.json`` and plots from one run's MCAP (pure: no rclpy).

Every number is recomputed from the recording (odometry, terrain, search status), not
taken from the nodes' own bookkeeping, so the report is an independent check of a run.
One module per job: :mod:`sar_mission.report_metrics` (motion, eta levels),
:mod:`sar_mission.report_summary` (summary.json; its layout is that module's docstring),
:mod:`sar_mission.report_plots` (the PNGs) and :mod:`sar_mission.report_detection`
(Figure 14). This one writes a run's report (:func:`write_report`), is the
``mission_report`` command and re-exports the names other code imports from here.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

from sar_common.presets import UavLimits, uav_limits
from sar_mission.mcap_data import link_summary, load_run, mission_events, recording_losses
from sar_mission.mission_config import MissionConfig, MissionConfigError, load_mission, process_parameters
from sar_mission.report_detection import DETECTION_MATCH_RADIUS_M, detection_evaluation, detection_report, truth_at
from sar_mission.report_metrics import (ETA_LEVELS, Motion, eta_figures, json_safe, motion, per_uav,
                                        recorded_min_height, speed_change_allowance, time_to_level)
from sar_mission.report_plots import DPI, plot_eta, plot_fields, plot_figure14, plot_motion, plot_trajectories
from sar_mission.report_summary import (TOLERANCE_ABS, TOLERANCE_REL, Violations, sensing_summary, summarize,
                                        summary_line)

__all__ = [  # what other code and the tests import from here
    "DETECTION_MATCH_RADIUS_M", "DPI", "ETA_LEVELS", "Motion", "TOLERANCE_ABS", "TOLERANCE_REL", "Violations",
    "detection_evaluation", "flown_mission", "main", "mission_inputs", "motion", "plot_figure14",
    "recorded_min_height", "sensing_summary", "speed_change_allowance", "summarize", "summary_line",
    "time_to_level", "truth_at", "write_report",
]
_GENERIC_STEMS = {"run", "mission", "recording", "record", "bag"}


def _label(path: Path) -> str:
    """A run's name in eta.png: its MCAP's stem, or its folder's for a generic stem (mission.mcap)."""
    return path.parent.name if path.stem in _GENERIC_STEMS and path.parent.name else path.stem


def flown_mission(mcap_path: str | Path) -> MissionConfig | None:
    """The mission a run flew: the ``mission.yaml`` beside its MCAP (the harness writes the
    resolved one there), parsed by :func:`sar_mission.mission_config.load_mission`; None
    without one. A file that is not a valid mission raises its MissionConfigError."""
    path = Path(mcap_path).parent / "mission.yaml"
    return load_mission(path) if path.is_file() else None


def mission_inputs(config: MissionConfig) -> tuple[dict[str, str], dict[str, float]]:
    """UAV presets and goal heights of a parsed mission, per UAV id. The goal height is the
    one its controller was started with: the mission's, unless the mission's ``nodes:``
    entry for the controller overrides it (the flight limits come from the recording:
    :func:`recorded_min_height`)."""
    goals = {}
    for uav in config.uavs:
        process = f"controller_{uav.id}"
        params = process_parameters(config, {process: {"goal_height": uav.goal_height}}, process)
        goals[uav.id] = float(params["goal_height"])
    return {u.id: u.preset for u in config.uavs}, goals


def _comparison_row(label: str, mcap_path: Path, eta: dict[str, float | None]) -> dict:
    """One run's line of summary.json's ``comparison`` from its :func:`eta_figures`."""
    return {"label": label, "mcap": str(mcap_path), "final_eta": eta["final"],
            **{key: value for key, value in eta.items() if key != "final"}}


def write_report(
    mcap_path: str | Path,
    out_dir: str | Path,
    uav_presets: dict[str, str],
    wall_time_s: float | None = None,
    compare_with: list[Path] | None = None,
    labels: list[str] | None = None,
    goal_heights: dict[str, float] | None = None,
    min_heights: dict[str, float] | None = None,
    mission: MissionConfig | None = None,
) -> dict:
    """Write ``out_dir/summary.json`` and the PNG plots for one run; return the summary.

    ``uav_presets`` maps UAV ids to Table 2 preset names (key ``"*"``: every other UAV).
    ``labels`` names the run and then each ``compare_with`` run in eta.png.
    ``goal_heights`` / ``min_heights`` map UAV ids (or ``"*"``) to the MPC goal height and
    the minimum height above terrain [m]. Goal heights left as None are those of ``mission``
    (:func:`mission_inputs`), by default the mission flown (:func:`flown_mission`) when the
    run has one; the minimum comes from the recording (:func:`recorded_min_height`: the
    controller's status, else /search/area), never from the mission.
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
    if goal_heights is None:
        mission = mission or flown_mission(mcap_path)
        goal_heights = mission_inputs(mission)[1] if mission else {}
    goal_heights = dict(goal_heights)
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
        comparison.append(_comparison_row(name, other_path, eta_figures(other.status, other.t_start)))
    if comparison:
        summary["comparison"] = json_safe([_comparison_row(names[0], mcap_path, summary["eta"])] + comparison)

    plot_trajectories(run, out / "trajectories.png")
    plot_eta(curves, out / "eta.png")
    plot_fields(run, out / "fields.png")
    for uav in run.uav_ids:
        track = run.tracks.get(uav)
        if track is None or len(track) < 3:
            continue
        h_min = per_uav(min_heights, uav, recorded_min_height(run, uav))
        plot_motion(uav, motion(track, run.terrain), limits.get(uav), h_min,
                    per_uav(goal_heights, uav), out / f"motion_{uav}.png", run.t_start)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _parse_pairs(items: list[str], what: str, convert: Callable[[str], Any]) -> dict:
    """``UAV=VALUE`` command-line pairs (a bare value: key ``"*"``, every UAV)."""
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
    parser.add_argument("run", type=Path,
                        help="run directory (with one .mcap, optionally the mission.yaml it flew) or .mcap file")
    parser.add_argument("--out", type=Path, help="output directory (default: <run dir>/report)")
    parser.add_argument("--compare", type=Path, nargs="*", default=[], help="other runs' MCAPs for eta.png")
    parser.add_argument("--labels", nargs="*", help="labels: this run, then each --compare run")
    parser.add_argument("--uav-preset", nargs="*", default=[], metavar="UAV=PRESET",
                        help="Table 2 preset per UAV, e.g. uav0=matrice_210_v2 (a bare name: every UAV)")
    parser.add_argument("--goal-height", nargs="*", default=[], metavar="UAV=METRES",
                        help="MPC goal height per UAV (a bare number: every UAV)")
    parser.add_argument("--wall-time", type=float, help="wall-clock duration of the run [s] (real-time factor)")
    parser.add_argument("--ignore-mission-yaml", action="store_true",
                        help="do not read the run's mission.yaml (e.g. an archived run whose scenario file is gone): "
                             "presets and goal heights from --uav-preset / --goal-height only")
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
        try:
            mission = None if args.ignore_mission_yaml else flown_mission(mcap_path)
        except MissionConfigError as err:
            raise MissionConfigError(f"{err} (--ignore-mission-yaml reports without it)") from None
        presets, goals = mission_inputs(mission) if mission else ({}, {})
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
