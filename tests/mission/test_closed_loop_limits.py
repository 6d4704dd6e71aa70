"""The closed search loop over real DDS with the MPC: every flight limit kept; and a refused
parameter stops the mission with the node's own message. (Beside test_closed_loop.py, whose
tests share one HEDAC mission: these fly their own, so they run on another worker.)"""
from __future__ import annotations

import numpy as np
import pytest

from sar_mission.harness import run_mission
from test_closed_loop import read_topic, short_config

pytestmark = pytest.mark.slow


def test_mpc_mission_keeps_every_limit(tmp_path, ros_domain) -> None:
    result = run_mission(short_config(duration=120.0, controller="mpc"), tmp_path / "mpc", domain_id=ros_domain,
                         progress=False)
    assert result.ok, result.reason
    summary = result.summary
    assert summary["violation_count"] == 0, summary.get("violations")
    odometry = read_topic(tmp_path / "mpc" / "mission.mcap", "/uav0/odom")
    statuses = read_topic(tmp_path / "mpc" / "mission.mcap", "/uav0/controller/status")
    last = {kv.key: kv.value for kv in statuses[-1][1].values}
    assert int(last["solves"]) > 100 and last["mode"] != "fallback", last
    (_, elevation), = read_topic(tmp_path / "mpc" / "mission.mcap", "/terrain/elevation")
    from sar_common.grid import GridSpec

    grid = GridSpec(elevation.origin.x, elevation.origin.y, elevation.resolution, elevation.width, elevation.height)
    terrain = np.asarray(elevation.data, dtype=float).reshape(grid.shape)
    xyz = np.array([(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z) for _, m in odometry])
    height = xyz[:, 2] - grid.sample_bilinear(terrain, xyz[:, 0], xyz[:, 1])
    climbed = np.argmax(height >= 35.0)
    assert height[climbed:].min() >= 35.0 - 0.05, "below the minimum height above terrain after take-off"
    assert np.median(height[climbed:]) == pytest.approx(55.0, abs=10.0)


def test_a_refused_parameter_fails_the_mission_with_the_nodes_message(tmp_path, ros_domain) -> None:
    config = short_config(duration=30.0)
    config.nodes["planner"] = {"alpha": -1.0}
    result = run_mission(config, tmp_path / "bad", domain_id=ros_domain, progress=False, report=False)
    assert not result.ok
    assert "planner" in result.reason and "alpha" in result.reason, result.reason
