"""Mission report: numbers from a synthetic, analytic mission recorded as real MCAP."""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from report_testlib import (
    BAD, DT, LINE_SPEED, MIN_HEIGHT, NOMINAL, PLANE, RADIUS, STATUS_PERIOD, WALL_PER_SIM, WOBBLE_PERIOD,
    Z_CIRCLE, write_run,
)
from matplotlib.image import imread

from sar_common.presets import uav_limits
from sar_mission import report
from sar_mission.mcap_data import RunData, Track, load_run
from sar_mission.mission_config import MissionConfig, load_mission
from sar_mission.report_summary import Violations

M210 = uav_limits("matrice_210_v2")
TWO_UAV_MISSION = Path(__file__).resolve().parents[2] / "src/sar_mission/config/two_uav_mission.yaml"


def _flown_mission_yaml(run_dir: Path, goal_uav1: float = 50.0, nodes: dict | None = None) -> MissionConfig:
    """The two-UAV mission (uav0 a Matrice 210, uav1 a Mavic) as the harness writes it beside
    its MCAP (the resolved MissionConfig, uavs under 'mission:'), uav1's goal at ``goal_uav1``."""
    config = load_mission(TWO_UAV_MISSION)
    config.uavs[1] = dataclasses.replace(config.uavs[1], goal_height=goal_uav1)
    config.nodes = dict(nodes or {})
    (run_dir / "mission.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
    return config


@pytest.fixture(scope="module")
def nominal(runs):
    return load_run(runs["nominal"])


@pytest.fixture(scope="module")
def bad(runs):
    return load_run(runs["bad"])


def test_report_load_run_reads_every_topic(nominal, bad):
    s = NOMINAL
    assert nominal.uav_ids == ["uav0", "uav1"]
    for uav in nominal.uav_ids:
        tr = nominal.tracks[uav]
        assert len(tr) == s.steps + 1
        assert np.all(np.diff(tr.t) > 0)
    assert nominal.tracks["uav0"].position[10] == pytest.approx(
        [RADIUS * math.cos(s.circle_speed / RADIUS * 1.0), RADIUS * math.sin(s.circle_speed / RADIUS * 1.0), Z_CIRCLE]
    )
    assert nominal.status.t.size == int(s.duration // STATUS_PERIOD) + 1
    # the last of the repeatedly published fields is kept
    assert nominal.coverage.revision == s.steps // 200 + 1 + (s.steps % 200 != 0)
    assert nominal.coverage.stamp == pytest.approx(s.duration)
    assert nominal.potential is not None and bad.potential is None
    assert nominal.terrain.grid.shape == (60, 60)
    assert [z.name for z in nominal.area.zones] == ["A", "B"]
    assert nominal.area.min_height_above_terrain == MIN_HEIGHT
    # DiagnosticStatus has no stamp: its sim time comes from /clock at the same log time,
    # although the recorder's log clock ran at WALL_PER_SIM of the sim rate.
    assert WALL_PER_SIM != 1.0
    ctrl = nominal.controllers["uav0"]
    assert ctrl.t == pytest.approx(nominal.status.t, abs=1e-6)
    assert "solve_time_ms" in ctrl.values and "solver_status" not in ctrl.values
    k_last = int(round(nominal.status.t[-1] / DT))
    assert nominal.controllers["uav1"].last == {"solves": str(k_last // 10), "solver_status": "ok"}


def test_report_summary_matches_analytic_mission(nominal):
    s = NOMINAL
    wall = 42.0
    summary = report.summarize(nominal, {"uav0": M210, "uav1": M210}, wall_time_s=wall, goal_heights={"*": 55.0})
    duration = s.steps * DT
    assert summary["run"]["sim_duration_s"] == pytest.approx(duration)
    assert summary["run"]["real_time_factor"] == pytest.approx(duration / wall)

    # eta = 1 - exp(-t/T): thresholds at T ln 2 and T ln 5, within one status sample
    T = s.eta_time_constant
    assert summary["eta"]["time_to_0_5_s"] == pytest.approx(T * math.log(2), abs=STATUS_PERIOD)
    assert summary["eta"]["time_to_0_8_s"] == pytest.approx(T * math.log(5), abs=STATUS_PERIOD)
    assert summary["eta"]["final"] == pytest.approx(1 - math.exp(-nominal.status.t[-1] / T))

    # distance = circumference * laps (uav0), speed * time (uav1)
    laps = duration / s.period
    u0, u1 = summary["uavs"]["uav0"], summary["uavs"]["uav1"]
    assert u0["distance_flown_m"] == pytest.approx(2 * math.pi * RADIUS * laps, rel=0.01)
    assert u1["distance_flown_m"] == pytest.approx(LINE_SPEED * duration, rel=0.01)
    assert summary["distance_flown_m"]["total"] == pytest.approx(u0["distance_flown_m"] + u1["distance_flown_m"])

    # circle: constant speed v, centripetal acceleration v^2 / r, no speed change, yaw rate v / r
    v = s.circle_speed
    assert u0["horizontal_speed_m_s"]["max"] == pytest.approx(v, rel=0.01)
    assert u0["horizontal_accel_magnitude_m_s2"]["max"] == pytest.approx(v**2 / RADIUS, rel=0.01)
    assert abs(u0["horizontal_accel_m_s2"]["max"]) < 1e-3 and abs(u0["horizontal_accel_m_s2"]["min"]) < 1e-3
    assert u0["turn_rate_rad_s"]["max"] == pytest.approx(v / RADIUS, rel=0.01)
    assert u0["vertical_speed_m_s"]["max"] == pytest.approx(0.0, abs=1e-9)
    # lowest point over the tilted plane: z - (a + r |grad|)
    a, b, c = PLANE
    assert u0["height_above_terrain_m"]["min"] == pytest.approx(Z_CIRCLE - a - RADIUS * math.hypot(b, c), abs=0.02)

    # uav1: height h0 + A sin(w t) above the plane along +x at LINE_SPEED
    w = 2 * math.pi / WOBBLE_PERIOD
    assert u1["height_above_terrain_m"]["min"] == pytest.approx(s.height_mean - s.height_amp, abs=0.02)
    assert u1["vertical_speed_m_s"]["max"] == pytest.approx(b * LINE_SPEED + s.height_amp * w, rel=0.01)
    assert u1["vertical_speed_m_s"]["min"] == pytest.approx(b * LINE_SPEED - s.height_amp * w, rel=0.01)
    assert u1["vertical_accel_m_s2"]["max"] == pytest.approx(s.height_amp * w**2, rel=0.02)
    assert u1["horizontal_speed_m_s"]["max"] == pytest.approx(LINE_SPEED, rel=0.01)

    # preset limits beside the measured values; goal height passed through
    assert u0["horizontal_speed_m_s"]["limit_max"] == M210.horizontal_speed_max
    assert u1["vertical_accel_m_s2"]["limit_min"] == M210.vertical_accel_min
    assert u0["height_above_terrain_m"]["limit_min"] == MIN_HEIGHT
    assert u1["height_above_terrain_m"]["goal"] == 55.0

    # images and controller figures from the last messages; missing keys are simply absent
    last_images = int(nominal.status.uavs["uav0"].images[-1])
    assert summary["images"]["per_uav"] == {"uav0": last_images, "uav1": last_images}
    steps_last = int(nominal.status.t[-1] / DT + 0.5)
    assert u0["controller"]["solves"] == steps_last // 10
    assert u0["controller"]["fallbacks"] == steps_last // 500
    assert u0["controller"]["guard_interventions"] == 0
    assert u0["controller"]["solver_status"] == "Solve_Succeeded"
    assert 2.5 <= u0["controller"]["solve_time_ms"]["mean"] <= 3.5
    assert "fallbacks" not in u1["controller"] and u1["controller"]["solves"] == steps_last // 10
    assert u0["no_fly_time_s"] == 0.0 and u0["max_outside_flight_area_m"] == 0.0

    assert summary["violations"] == []
    assert summary["notes"] == []
    json.dumps(summary, allow_nan=False)  # JSON-safe


def test_report_violations_detected(nominal, bad):
    # uav0 at 12 m/s > 10 m/s; uav1 dips to 30 m < 35 m above terrain
    summary = report.summarize(bad, {"uav0": M210, "uav1": M210})
    found = {(v["uav"], v["quantity"], v["bound"]) for v in summary["violations"]}
    assert found == {("uav0", "horizontal_speed", "max"), ("uav1", "height_above_terrain", "min")}
    speed = next(v for v in summary["violations"] if v["quantity"] == "horizontal_speed")
    assert speed["value"] == pytest.approx(BAD.circle_speed, rel=0.01) and speed["limit"] == 10.0
    height = next(v for v in summary["violations"] if v["quantity"] == "height_above_terrain")
    assert height["value"] == pytest.approx(BAD.height_mean - BAD.height_amp, abs=0.02)
    # first dip below 35 m (less the tolerance): 45 + 15 sin(w t) = level on the way down
    level = MIN_HEIGHT - max(report.TOLERANCE_REL * MIN_HEIGHT, report.TOLERANCE_ABS["height"])
    w = 2 * math.pi / WOBBLE_PERIOD
    t_first = (math.pi + math.asin((BAD.height_mean - level) / BAD.height_amp)) / w
    assert height["first_time_s"] == pytest.approx(t_first, abs=2 * DT)

    # a limit the nominal run exceeds only when it is tightened
    tight = dataclasses.replace(M210, vertical_accel_max=0.05)
    summary = report.summarize(nominal, {"uav0": M210, "uav1": tight})
    assert [(v["uav"], v["quantity"], v["bound"]) for v in summary["violations"]] == [("uav1", "vertical_accel", "max")]

    # without a preset the kinematic limits are not checked, and the report says so
    summary = report.summarize(bad, {"uav1": M210})
    assert {v["quantity"] for v in summary["violations"]} == {"height_above_terrain"}
    assert any("uav0" in note and "preset" in note for note in summary["notes"])


def test_report_motion_tangential_acceleration_and_braking():
    # straight line: accelerate at 1.5 m/s^2 for 4 s, cruise, brake at -3 m/s^2 to rest
    t = np.arange(0.0, 12.0 + 1e-9, 0.05)
    v = np.clip(np.minimum(1.5 * t, 6.0), 0.0, None)
    v = np.where(t > 8.0, np.maximum(6.0 - 3.0 * (t - 8.0), 0.0), v)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    track = Track(t=t, position=np.column_stack([x, 0.5 * x, np.full_like(x, 40.0)]), yaw=np.zeros_like(t))
    m = report.motion(track, None)
    scale = math.hypot(1.0, 0.5)  # the line runs along (1, 0.5)
    assert np.nanmax(m.a_h) == pytest.approx(1.5 * scale, rel=0.02)
    assert np.nanmin(m.a_h) == pytest.approx(-3.0 * scale, rel=0.02)
    assert m.distance_h == pytest.approx(x[-1] * scale, rel=1e-9)
    assert m.height is None
    lim = dataclasses.replace(M210, horizontal_accel_min=-2.0)
    checks = Violations()
    checks.check("u", "horizontal_accel", m.t_a, m.a_h, lim.horizontal_accel_min, "min", "accel")
    checks.check("u", "horizontal_accel", m.t_a, m.a_h, lim.horizontal_accel_max, "max", "accel")
    assert [(v["quantity"], v["bound"]) for v in checks.items] == [("horizontal_accel", "min")]
    assert checks.items[0]["first_time_s"] == pytest.approx(8.0, abs=0.1)


def test_report_time_to_level_interpolates():
    t = np.array([10.0, 11.0, 12.0, 13.0])
    eta = np.array([0.0, 0.4, 0.6, 0.7])
    assert report.time_to_level(t, eta, 0.5, t0=10.0) == pytest.approx(1.5)
    assert report.time_to_level(t, eta, 0.8, t0=10.0) is None
    assert report.time_to_level(t, eta, 0.0, t0=10.0) == 0.0
    # NaN samples are skipped: interpolate between t = 10 and t = 12
    assert report.time_to_level(t, np.array([0.0, np.nan, 0.6, 0.7]), 0.5) == pytest.approx(10.0 + 2.0 * 5.0 / 6.0)


def _assert_png(path, min_size=(300, 300)):
    assert path.is_file() and path.stat().st_size > 10_000, path
    img = imread(path)
    assert img.shape[0] >= min_size[0] and img.shape[1] >= min_size[1], (path, img.shape)
    rgb = img[..., :3]
    assert rgb.std() > 0.05, f"{path} looks blank"
    q = (rgb.reshape(-1, 3) * 255).astype(np.uint32)
    assert np.unique(q[:, 0] << 16 | q[:, 1] << 8 | q[:, 2]).size > 50, f"{path} has too few colours"
    return img


def test_report_write_report_plots_and_json(runs, tmp_path):
    out = tmp_path / "report"
    summary = report.write_report(
        runs["nominal"], out, {"*": "matrice_210_v2"}, wall_time_s=30.0,
        compare_with=[runs["bad"]], labels=["HEDAC", "lawnmower"],
    )
    assert json.loads((out / "summary.json").read_text()) == summary
    assert [c["label"] for c in summary["comparison"]] == ["HEDAC", "lawnmower"]
    slow = summary["comparison"][1]
    assert slow["time_to_0_5_s"] == pytest.approx(BAD.eta_time_constant * math.log(2), abs=STATUS_PERIOD)
    assert slow["time_to_0_8_s"] is None  # 1 - exp(-125/90) < 0.8
    names = {p.name for p in out.glob("*.png")}
    assert names == {"trajectories.png", "eta.png", "fields.png", "motion_uav0.png", "motion_uav1.png"}
    img = _assert_png(out / "trajectories.png")
    assert img.shape[1] == round(9 * report.DPI)
    for name in names - {"trajectories.png"}:
        _assert_png(out / name)

    # the run without a potential (lawnmower) still gets every plot
    out_bad = tmp_path / "bad"
    report.write_report(runs["bad"], out_bad, {})
    assert len(list(out_bad.glob("*.png"))) == 5
    _assert_png(out_bad / "fields.png")

    with pytest.raises(ValueError, match="labels"):
        report.write_report(runs["nominal"], tmp_path / "x", {}, compare_with=[runs["bad"]], labels=["one"])


def test_report_cli_reads_mission_yaml(runs, tmp_path, capsys):
    run_dir = tmp_path / "run_0001"
    run_dir.mkdir()
    shutil.copy(runs["bad"], run_dir / "run.mcap")
    # the controller's own goal height, when the mission's nodes: entry overrides it, is the one it flew
    _flown_mission_yaml(run_dir, goal_uav1=50.0, nodes={"controller_uav0": {"goal_height": 60.0}})
    assert report.main([str(run_dir), "--wall-time", "20"]) == 0
    summary = json.loads((run_dir / "report" / "summary.json").read_text())
    assert summary["uavs"]["uav0"]["preset"] == "matrice_210_v2"
    assert summary["uavs"]["uav1"]["preset"] == "mavic_2_enterprise_dual"
    assert summary["uavs"]["uav1"]["horizontal_speed_m_s"]["limit_max"] == 8.0
    assert summary["uavs"]["uav1"]["height_above_terrain_m"]["goal"] == 50.0
    assert summary["uavs"]["uav0"]["height_above_terrain_m"]["goal"] == 60.0
    assert summary["run"]["real_time_factor"] == pytest.approx(BAD.duration / 20.0)
    # the Mavic's slower descent limit (-2 m/s) flags uav1's -2.28 m/s as well
    found = {(v["uav"], v["quantity"], v["bound"]) for v in summary["violations"]}
    assert found == {("uav0", "horizontal_speed", "max"), ("uav1", "height_above_terrain", "min"),
                     ("uav1", "vertical_speed", "min")}
    assert "3 limit violation(s)" in capsys.readouterr().out

    # command-line presets override mission.yaml; an .mcap path works as well
    out = tmp_path / "cli_out"
    assert report.main([str(run_dir / "run.mcap"), "--out", str(out), "--uav-preset", "uav1=matrice_210_v2",
                        "--compare", str(runs["nominal"]), "--labels", "lawnmower", "HEDAC"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["uavs"]["uav1"]["preset"] == "matrice_210_v2"
    assert [c["label"] for c in summary["comparison"]] == ["lawnmower", "HEDAC"]

    assert report.main([str(tmp_path / "missing")]) == 2
    assert report.main([str(run_dir), "--uav-preset", "uav0=no_such_uav", "--out", str(tmp_path / "y")]) == 2
    assert "no_such_uav" in capsys.readouterr().err

    # a mission.yaml the mission parser rejects is a clear error, not a silently ignored file
    (run_dir / "mission.yaml").write_text(yaml.safe_dump({"uavs": [{"id": "uav0", "preset": "matrice_210_v2"}]}))
    assert report.main([str(run_dir), "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert "mission.yaml" in err and "missing key 'mission'" in err and "--ignore-mission-yaml" in err
    assert not (tmp_path / "z" / "summary.json").exists()
    # ... which the report can be told to leave aside: then the command line says it all
    assert report.main([str(run_dir), "--out", str(tmp_path / "z"), "--ignore-mission-yaml",
                        "--uav-preset", "mavic_2_enterprise_dual", "--goal-height", "uav1=45"]) == 0
    summary = json.loads((tmp_path / "z" / "summary.json").read_text())
    assert {u: e["preset"] for u, e in summary["uavs"].items()} == {"uav0": "mavic_2_enterprise_dual",
                                                                    "uav1": "mavic_2_enterprise_dual"}
    assert [summary["uavs"][u]["height_above_terrain_m"]["goal"] for u in ("uav0", "uav1")] == [None, 45.0]


def test_report_rejects_unreadable_recordings(runs, tmp_path):
    data = runs["nominal"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot read"):
        load_run(cut)
    with pytest.raises(FileNotFoundError):
        load_run(tmp_path / "absent.mcap")
    with pytest.raises(ValueError, match="wall_time_s"):
        report.summarize(load_run(runs["nominal"]), {}, wall_time_s=0.0)


def test_report_reads_harness_mission_yaml(runs, tmp_path):
    # the harness's resolved mission.yaml (uavs under 'mission:'), as MissionConfig writes it
    run_dir = tmp_path / "hedac"
    run_dir.mkdir()
    shutil.copy(runs["nominal"], run_dir / "mission.mcap")
    config = _flown_mission_yaml(run_dir, goal_uav1=50.0)
    flown = report.flown_mission(run_dir / "mission.mcap")
    assert flown.uavs == config.uavs and flown.source == str(run_dir / "mission.yaml")
    assert report.mission_inputs(flown) == ({"uav0": "matrice_210_v2", "uav1": "mavic_2_enterprise_dual"},
                                            {"uav0": config.uavs[0].goal_height, "uav1": 50.0})
    assert report.flown_mission(runs["nominal"]) is None  # no mission.yaml beside it

    summary = report.write_report(run_dir / "mission.mcap", run_dir, {u.id: u.preset for u in config.uavs},
                                  wall_time_s=12.5)
    assert summary["uavs"]["uav0"]["height_above_terrain_m"]["goal"] == config.uavs[0].goal_height
    h1 = summary["uavs"]["uav1"]["height_above_terrain_m"]
    # the goal from the YAML; the minimum from the recording (its /search/area: 35 m), not the YAML
    assert h1 | {"min": None, "mean": None, "mean_minus_goal": None} == {
        "min": None, "mean": None, "mean_minus_goal": None, "limit_min": MIN_HEIGHT, "goal": 50.0}
    assert h1["mean_minus_goal"] == pytest.approx(h1["mean"] - 50.0)
    assert summary["violations"] == [] and summary["violation_count"] == 0
    assert summary["final_eta"] == summary["eta"]["final"]
    assert summary["time_to_eta_0.5"] == summary["eta"]["time_to_0_5_s"]
    assert summary["real_time_factor"] == pytest.approx(NOMINAL.duration / 12.5)
    assert (run_dir / "summary.json").is_file() and (run_dir / "motion_uav1.png").is_file()


def _sim_track(preset: str, seed: int, steps: int = 3000) -> Track:
    """An aggressive random flight through the simulator's own limited kinematics."""
    from sim_uav.kinematics import Setpoint, VehicleState, step

    lim = uav_limits(preset)
    rng = np.random.default_rng(seed)
    state, setpoint, rows = VehicleState(z=50.0), Setpoint(), []
    for k in range(steps):
        if k % 40 == 0 or rng.random() < 0.03:  # abrupt setpoint jumps, from hover to beyond v_max
            speed, heading = rng.uniform(0.0, 1.2 * lim.horizontal_speed_max), rng.uniform(-math.pi, math.pi)
            setpoint = Setpoint(vx=speed * math.cos(heading), vy=speed * math.sin(heading), vz=rng.uniform(-4.0, 6.0))
        state = step(state, setpoint, lim, DT, 0.3)
        rows.append((state.t, state.x, state.y, state.z))
    a = np.array(rows)
    return Track(t=a[:, 0], position=a[:, 1:], yaw=np.zeros(len(a)))


def test_report_simulator_flights_stay_within_limits():
    # The simulator honours Table 2: finite differences of its odometry must not raise
    # false violations, even in sharp turns near standstill; a tightened limit must.
    presets = {"uav0": "matrice_210_v2", "uav1": "mavic_2_enterprise_dual"}
    tracks = {u: _sim_track(p, seed) for seed, (u, p) in enumerate(presets.items())}
    run = RunData(path=Path("sim"), uav_ids=list(tracks), tracks=tracks, status=None, controllers={},
                  terrain=None, area=None, coverage=None, undetected=None, potential=None, prior=None,
                  clock=np.zeros(0))
    limits = {u: uav_limits(p) for u, p in presets.items()}
    summary = report.summarize(run, limits)
    assert summary["violations"] == []
    for uav, lim in limits.items():
        entry = summary["uavs"][uav]
        # the flight really pushes the limits it is checked against
        assert entry["horizontal_speed_m_s"]["max"] > 0.95 * lim.horizontal_speed_max
        assert entry["vertical_accel_m_s2"]["max"] == pytest.approx(lim.vertical_accel_max, rel=0.01)
        assert entry["horizontal_accel_m_s2"]["min"] == pytest.approx(lim.horizontal_accel_min, rel=0.05)
    tight = {u: dataclasses.replace(lim, horizontal_accel_max=0.8 * lim.horizontal_accel_max) for u, lim in limits.items()}
    found = {(v["uav"], v["quantity"], v["bound"]) for v in report.summarize(run, tight)["violations"]}
    assert found == {("uav0", "horizontal_accel", "max"), ("uav1", "horizontal_accel", "max")}


def test_report_geofence_no_fly_and_ceiling(nominal):
    # a diagonal pass through the no-fly square (100..125 m) that climbs above the 150 m ceiling
    t = np.arange(0.0, 40.0 + 1e-9, DT)
    x = y = 60.0 + 2.0 * t                      # inside the no-fly square for 20 < t < 32.5
    z = 100.0 + 2.0 * t                         # above 150 m after t = 25 s
    track = Track(t=t, position=np.column_stack([x, y, z]), yaw=np.zeros_like(t))
    run = dataclasses.replace(nominal, uav_ids=["uav9"], tracks={"uav9": track}, status=None, controllers={})
    summary = report.summarize(run, {"uav9": M210})
    entry = summary["uavs"]["uav9"]
    assert entry["no_fly_time_s"] == pytest.approx(12.5, abs=2 * DT)
    # the pass leaves the 130 m flight area at t = 35 s and ends 10 m * sqrt(2) outside its corner
    assert entry["max_outside_flight_area_m"] == pytest.approx(10.0 * math.sqrt(2), abs=0.01)
    found = {v["quantity"]: v for v in summary["violations"]}
    assert set(found) == {"no_fly_zone", "altitude"}
    ceiling = 150.0 + max(report.TOLERANCE_REL * 150.0, report.TOLERANCE_ABS["altitude"])
    assert found["altitude"]["value"] == pytest.approx(180.0)
    assert found["altitude"]["first_time_s"] == pytest.approx((ceiling - 100.0) / 2.0, abs=DT)


def test_report_mean_height_against_goal_and_sensing_model(nominal, tmp_path):
    s = NOMINAL
    summary = report.summarize(nominal, {"uav0": M210, "uav1": M210}, goal_heights={"*": 55.0})
    h = summary["uavs"]["uav1"]["height_above_terrain_m"]
    assert h["mean_minus_goal"] == pytest.approx(h["mean"] - 55.0)
    assert h["mean"] == pytest.approx(s.height_mean, abs=s.height_amp)  # h0 + A sin(w t) over the run

    # the sensing model as run_mission records it: MCAP metadata, values JSON
    from report_testlib import McapRun, stamp
    from sar_interfaces.msg import SearchStatus, UavSearchStatus

    path = tmp_path / "sensing.mcap"
    out = McapRun(path)
    out._writer.add_metadata("sensing_model", {"recall_table": "/x/recall_paper_table1.csv",
                                                "recall_table_gsd_cm": "[0.5, 6.5]",
                                                "capture_interval_s": '{"uav0": 2.0}'})
    for k, gsd in enumerate((1.0, 2.0, 9.0)):
        status = SearchStatus(run_id="s", valid=True)
        status.header.stamp = stamp(2.0 * (k + 1))
        status.uavs.append(UavSearchStatus(uav_id="uav0", images=k + 1, gsd=gsd, last_image_stamp=stamp(2.0 * k)))
        out.write("/search/status", status, int(2e9 * (k + 1)))
    out.close()
    sensing = report.sensing_summary(path, load_run(path))
    assert sensing["recall_table"] == "/x/recall_paper_table1.csv"
    assert sensing["recall_table_gsd_cm"] == [0.5, 6.5] and sensing["capture_interval_s"] == {"uav0": 2.0}
    assert sensing["capture_nadir_gsd_cm"]["uav0"] == {"mean": 4.0, "max": 9.0,
                                                       "fraction_beyond_table": pytest.approx(1 / 3)}
    # a recording without the record (another recorder): no sensing model
    assert report.sensing_summary(nominal.path, nominal) is None


def test_report_takes_the_minimum_height_the_controller_flew_under(tmp_path):
    """The effective minimum of a UAV is its controller's, as controller/status recorded it
    (search area known), over /search/area's; the mission.yaml beside the run does not change
    it, and one that still sets a minimum of its own is refused by the mission parser."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    write_run(run_dir / "mission.mcap", dataclasses.replace(NOMINAL, uav1_status_min_height=42.0))
    config = _flown_mission_yaml(run_dir)
    data = config.to_dict()
    for entry in data["mission"]["uavs"]:
        entry["min_height_above_terrain"] = 10.0
    (run_dir / "mission.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ValueError, match=r"uavs\[0\]\.min_height_above_terrain"):
        report.write_report(run_dir / "mission.mcap", run_dir, {"*": "matrice_210_v2"})
    _flown_mission_yaml(run_dir)
    summary = report.write_report(run_dir / "mission.mcap", run_dir, {"*": "matrice_210_v2"})
    assert summary["uavs"]["uav1"]["height_above_terrain_m"]["goal"] == 50.0  # the mission's, read beside the MCAP
    assert summary["uavs"]["uav0"]["height_above_terrain_m"]["limit_min"] == MIN_HEIGHT  # no status key: the area's
    assert summary["uavs"]["uav1"]["height_above_terrain_m"]["limit_min"] == 42.0
    # the nominal uav1 dips to 40 m: below the 42 m it flew under
    assert [(v["uav"], v["quantity"], v["limit"]) for v in summary["violations"]] == [
        ("uav1", "height_above_terrain", 42.0)]
