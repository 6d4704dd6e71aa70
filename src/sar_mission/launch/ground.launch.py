"""ros2 launch sar_mission ground.launch.py peers:=10.0.0.2[,10.0.0.3] [mission:=FILE] [run_dir:=DIR]

The ground station's share of the mission (run_mission --role ground): mcap_recorder,
terrain_server, coverage_node and the planner, every node with the radio link's Fast DDS
profile (UDP only, unicast discovery of ``peers``, the aircraft's addresses) written into
``run_dir``. Each aircraft runs onboard.launch.py. Without ``peers`` the nodes keep the
environment's DDS settings.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sar_mission.launch_roles import role_actions, split_list
from sar_mission.mission_config import default_mission_path


def _default_params(package: str, node_file: str) -> list[str]:
    path = Path(get_package_share_directory(package)) / "config" / f"{node_file}.yaml"
    return [str(path)] if path.exists() else []


def _nodes(context, *args, **kwargs):
    mission_file = LaunchConfiguration("mission").perform(context) or str(default_mission_path())
    run_dir = Path(LaunchConfiguration("run_dir").perform(context)).expanduser().resolve()
    peers = split_list(LaunchConfiguration("peers").perform(context))
    return role_actions(mission_file, run_dir, "ground", [], peers, Node, SetEnvironmentVariable, _default_params)


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in scenario)"),
        DeclareLaunchArgument("run_dir", default_value="runs/ground", description="output folder"),
        DeclareLaunchArgument("peers", default_value="", description="aircraft addresses, comma separated"),
        OpaqueFunction(function=_nodes),
    ])
