"""The mission's cores in one process without DDS (sar_mission.core_loop)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from sar_mission.core_loop import COMPONENTS, CoreLoopResult, core_loop_figures, run_core_loop
from sar_mission.mission_config import default_mission_path, load_mission

SHORT_S = 60.0
HEIGHT_TOLERANCE = 0.35  # [m] the report's: max(1 % of 35 m, 0.1 m)


def default_config():
    return load_mission(default_mission_path())


@pytest.fixture(scope="module")
def short_runs() -> tuple[CoreLoopResult, CoreLoopResult]:
    """The default mission for SHORT_S, and again for half of it (a prefix of the same flight)."""
    config = default_config()
    return run_core_loop(config, SHORT_S), run_core_loop(config, SHORT_S / 2)


def test_imports_no_rclpy() -> None:
    code = "import sys, sar_mission.core_loop; assert 'rclpy' not in sys.modules, 'rclpy imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_default_mission_searches(short_runs) -> None:
    result = short_runs[0]
    assert result.sim_time == pytest.approx(SHORT_S)
    assert result.steps == 600
    assert result.images == 30  # X5S: one image every 2 s
    assert len(result.eta_samples) == result.images
    assert 0.0 < result.eta < 1.0
    etas = [eta for _, eta in result.eta_samples]
    assert etas == sorted(etas)
    assert result.distance_flown["uav0"] > 300.0  # climbing first, then up to 23 m/s


def test_no_limit_is_broken(short_runs) -> None:
    result = short_runs[0]
    h_min = result.limits["min_height_above_terrain"]
    assert result.min_height_above_terrain["uav0"] >= h_min - HEIGHT_TOLERANCE  # also: it climbed to h_min
    assert result.max_altitude["uav0"] <= result.limits["max_altitude"]


def test_deterministic(short_runs) -> None:
    full, half = short_runs
    assert half.images == full.images // 2
    assert half.eta_samples == full.eta_samples[:half.images]  # bit-identical, whatever the machine's speed


def test_figures_account_for_the_components() -> None:
    figures = core_loop_figures(default_config(), 5.0)
    assert figures["sim_time"] == pytest.approx(5.0)
    assert set(figures["ms_per_sim_s"]) == set(COMPONENTS) | {"other"}
    assert all(v >= 0.0 for v in figures["ms_per_sim_s"].values())
    assert figures["rtf"] > 0.0


def test_unsupported_missions_are_refused() -> None:
    config = default_config()
    config.autopilot = "mavlink"
    with pytest.raises(ValueError, match="autopilot sim"):
        run_core_loop(config, 1.0)


@pytest.mark.slow
def test_agrees_with_the_dds_graph(tmp_path) -> None:
    """The graph in lockstep computes what the loop computes: the same eta at every capture."""
    import numpy as np

    from sar_mission.harness import run_mission
    from sar_mission.mcap_data import load_run

    config = default_config()
    config.end_sim_time = SHORT_S
    config.end_eta_target = 1.0
    graph = run_mission(config, tmp_path / "run", progress=False, report=False)
    assert graph.ok, graph.reason
    run = load_run(tmp_path / "run" / "mission.mcap")
    graph_eta = {round(float(t), 6): float(e) for t, e in zip(run.status.t, run.status.eta)}
    loop = run_core_loop(config, SHORT_S)
    assert loop.images == 30
    for t, eta in loop.eta_samples:
        assert graph_eta[round(t, 6)] == pytest.approx(eta, rel=0.0, abs=1e-9), f"eta at t = {t} s"
    track = run.tracks["uav0"]  # the distance as the coverage node sums it: between the poses (every 0.5 s)
    at_poses = (track.t <= SHORT_S + 1e-9) & (np.abs(track.t / 0.5 - np.round(track.t / 0.5)) < 1e-6)
    xy = track.position[at_poses, :2]
    assert len(xy) == int(SHORT_S / 0.5) + 1
    assert float(np.hypot(*np.diff(xy, axis=0).T).sum()) == pytest.approx(loop.distance_flown["uav0"], rel=1e-9)
