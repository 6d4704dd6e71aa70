"""ros2 launch sar_mission onboard.launch.py uav:=uav0 peers:=10.0.0.1 [mission:=FILE] [run_dir:=DIR]

An aircraft's share of the mission (run_mission --role onboard --uav ID): its controller
(link-loss behaviour on), its detector when the mission runs one, its mavlink_bridge with
``autopilot: mavlink`` (the simulated vehicles, sim_uav, with the mission's first UAV),
and its flight log (onboard_recorder), every node with the radio link's Fast DDS profile
for ``peers`` (the ground station's and the other aircraft's addresses).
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
    uavs = split_list(LaunchConfiguration("uav").perform(context))
    return role_actions(mission_file, run_dir, "onboard", uavs, peers, Node, SetEnvironmentVariable, _default_params)


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in scenario)"),
        DeclareLaunchArgument("run_dir", default_value="runs/onboard", description="output folder"),
        DeclareLaunchArgument("uav", description="the aircraft (UAV ids, comma separated) this host carries"),
        DeclareLaunchArgument("peers", default_value="", description="ground and other aircraft addresses, comma separated"),
        OpaqueFunction(function=_nodes),
    ])
