"""ros2 launch sar_mission search_mission.launch.py [mission:=FILE] [run_dir:=DIR]

The same graph the harness (run_mission) starts, for real ROS 2 Jazzy installs: every
node in its own process, parameters from each package's config/<node>.yaml merged with
what the mission YAML implies (sar_mission.mission_config, shared with the harness).
The harness adds end conditions, progress and the report; with launch, stop with Ctrl-C
and run `ros2 run sar_mission mission_report RUN_DIR` afterwards.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sar_mission.mission_config import (
    controller_executable,
    default_mission_path,
    load_mission,
    node_parameters,
    planner_executable,
)


def _default_params(package: str, node_file: str) -> list[str]:
    path = Path(get_package_share_directory(package)) / "config" / f"{node_file}.yaml"
    return [str(path)] if path.exists() else []


def _nodes(context, *args, **kwargs):
    mission_file = LaunchConfiguration("mission").perform(context) or str(default_mission_path())
    run_dir = Path(LaunchConfiguration("run_dir").perform(context)).expanduser().resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    config = load_mission(mission_file)
    implied = node_parameters(config, run_dir, run_id=f"{config.name}-launch")
    planner_pkg, planner_exe = planner_executable(config)
    controller_pkg, controller_exe = controller_executable(config)
    actions = [
        Node(package="mission_recorder", executable="mcap_recorder", name="mcap_recorder",
             parameters=_default_params("mission_recorder", "mcap_recorder") + [implied["mcap_recorder"]]),
        Node(package="terrain_server", executable="terrain_server", name="terrain_server",
             parameters=_default_params("terrain_server", "terrain_server") + [implied["terrain_server"]]),
        Node(package="coverage_tracker", executable="coverage_node", name="coverage_node",
             parameters=_default_params("coverage_tracker", "coverage_node") + [implied["coverage_node"]]),
        Node(package=planner_pkg, executable=planner_exe, name=planner_exe,
             parameters=_default_params(planner_pkg, planner_exe) + [implied["planner"]]),
    ]
    for uav in config.uavs:
        actions.append(
            Node(package=controller_pkg, executable=controller_exe, name=controller_exe, namespace=uav.id,
                 parameters=_default_params(controller_pkg, controller_exe) + [implied[f"controller_{uav.id}"]])
        )
        if config.camera.detector:
            actions.append(
                Node(package="yolo_detector", executable="yolo_detector", name="yolo_detector", namespace=uav.id,
                     parameters=_default_params("yolo_detector", "yolo_detector") + [implied[f"detector_{uav.id}"]])
            )
    actions.append(
        Node(package="sim_uav", executable="sim_uav", name="sim_uav",
             parameters=_default_params("sim_uav", "sim_uav") + [implied["sim_uav"]])
    )
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in scenario)"),
        DeclareLaunchArgument("run_dir", default_value="runs/launch", description="output folder (MCAP, checkpoints)"),
        OpaqueFunction(function=_nodes),
    ])
