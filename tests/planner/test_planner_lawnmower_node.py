"""lawnmower_planner's parameters as a process: per-UAV goal heights set each UAV's line
spacing; bad values stop the node with a clear message."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wait_testlib import scaled

CONFIG = Path(__file__).resolve().parents[2] / "src" / "hedac_planner" / "config" / "lawnmower_planner.yaml"


def node_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "hedac_planner.lawnmower_planner_node", "--ros-args",
            "--params-file", str(CONFIG), *args]


def test_goal_heights_per_uav_set_the_line_spacing(tmp_path, ros_domain) -> None:
    log = tmp_path / "node.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(node_command(
            "-p", "uav_ids:=[uav0,uav1]", "-p", "uav_presets:=[matrice_210_v2,matrice_210_v2]",
            "-p", "goal_heights:=[55.0,80.0]"), env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain)),
            stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + scaled(60.0)
            while "line spacing" not in log.read_text(errors="replace") and time.monotonic() < deadline:
                assert proc.poll() is None, log.read_text(errors="replace")
                time.sleep(0.2)
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    text = log.read_text(errors="replace")
    # X5S, 64.7 deg across track, 20 % side overlap: 0.8 x 2 h tan(32.35 deg).
    assert "uav0: 55.7 m at 55 m, uav1: 81.1 m at 80 m" in text, text


@pytest.mark.parametrize(
    "args, message",
    [
        (["-p", "uav_ids:=[uav0,uav1]", "-p", "uav_presets:=[matrice_210_v2,matrice_210_v2]",
              "-p", "goal_heights:=[55.0,60.0,70.0]"], "'goal_heights' has 3 entries for 2 UAV ids"),
        (["-p", "goal_heights:=[-5.0]"], "'goal_heights' must be in [1, 1000] m"),
        (["-p", "line_angle:=north"], "'line_angle' must be 'auto' or an angle in degrees"),
        (["-p", "fence_clearance:=-1.0"], "fence_clearance"),
    ],
)
def test_bad_parameters_stop_the_node(ros_domain, args, message) -> None:
    from sar_common.ros.node_main import EXIT_BAD_PARAMETER

    result = subprocess.run(node_command(*args), env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain)),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == EXIT_BAD_PARAMETER, result.stderr
    assert "[lawnmower_planner]: bad parameter:" in result.stderr and message in result.stderr
    assert "Traceback" not in result.stderr
