"""ros2 launch sar_mission search_mission.launch.py [mission:=FILE] [run_dir:=DIR] [live:=true]

The same graph the harness (run_mission) starts, for real ROS 2 Jazzy installs: every
node in its own process, parameters from each package's config/<node>.yaml, then what the
mission YAML implies (sar_mission.mission_config, shared with the harness), then the
mission's own ``nodes:`` overrides. The harness adds end conditions, progress and the
report; with launch, stop with Ctrl-C and run `ros2 run sar_mission mission_report RUN_DIR`
afterwards.

With ``autopilot: mavlink`` in the mission, one mavlink_bridge per UAV replaces sim_uav,
for real vehicles: give each bridge its link in the mission, e.g.
``nodes: {bridge_uav0: {connection_url: "serial:/dev/ttyUSB0:921600"}}`` (the implied
default is the harness's local MAVLink vehicle simulator, which launch does not start:
use ``run_mission --autopilot mavlink`` for that).
"""
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sar_mission.launch_roles import package_default_files, role_actions
from sar_mission.mission_config import default_mission_path


def _nodes(context, *args, **kwargs):
    mission_file = LaunchConfiguration("mission").perform(context) or str(default_mission_path())
    run_dir = Path(LaunchConfiguration("run_dir").perform(context)).expanduser().resolve()
    live = LaunchConfiguration("live").perform(context).lower() in ("1", "true")
    # the harness's graph (mission_config.process_specs), every node in its own process
    return role_actions(mission_file, run_dir, "all", [], [], Node, SetEnvironmentVariable, package_default_files,
                        live=live)


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in scenario)"),
        DeclareLaunchArgument("run_dir", default_value="runs/launch", description="output folder (MCAP, checkpoints)"),
        DeclareLaunchArgument("live", default_value="false",
                              description="true: Foxglove WebSocket server (live_view) on the mission's port, 8765"),
        OpaqueFunction(function=_nodes),
    ])
