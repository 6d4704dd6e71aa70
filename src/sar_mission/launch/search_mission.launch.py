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
    process_parameters,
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

    def parameters(package: str, node_file: str, process: str) -> list:
        # package defaults < what the mission implies < the mission's own overrides
        return _default_params(package, node_file) + [process_parameters(config, implied, process)]

    controller_pkg, controller_exe = controller_executable(config)
    actions = [
        Node(package="mission_recorder", executable="mcap_recorder", name="mcap_recorder",
             parameters=parameters("mission_recorder", "mcap_recorder", "mcap_recorder")),
        Node(package="terrain_server", executable="terrain_server", name="terrain_server",
             parameters=parameters("terrain_server", "terrain_server", "terrain_server")),
        Node(package="coverage_tracker", executable="coverage_node", name="coverage_node",
             parameters=parameters("coverage_tracker", "coverage_node", "coverage_node")),
        Node(package=planner_pkg, executable=planner_exe, name=planner_exe,
             parameters=parameters(planner_pkg, planner_exe, "planner")),
    ]
    for uav in config.uavs:
        actions.append(
            Node(package=controller_pkg, executable=controller_exe, name=controller_exe, namespace=uav.id,
                 parameters=parameters(controller_pkg, controller_exe, f"controller_{uav.id}"))
        )
        if config.camera.detector:
            actions.append(
                Node(package="yolo_detector", executable="yolo_detector", name="yolo_detector", namespace=uav.id,
                     parameters=parameters("yolo_detector", "yolo_detector", f"detector_{uav.id}"))
            )
        if config.autopilot == "mavlink":
            actions.append(
                Node(package="mavlink_bridge", executable="mavlink_bridge", name="mavlink_bridge", namespace=uav.id,
                     parameters=parameters("mavlink_bridge", "mavlink_bridge", f"bridge_{uav.id}"))
            )
    if config.viz:
        actions.append(
            Node(package="sar_live_view", executable="viz_node", name="viz_node",
                 parameters=parameters("sar_live_view", "viz_node", "viz_node"))
        )
    if config.live_view or LaunchConfiguration("live").perform(context).lower() in ("1", "true"):
        actions.append(
            Node(package="sar_live_view", executable="live_view", name="live_view",
                 parameters=parameters("sar_live_view", "live_view", "live_view"))
        )
    if config.autopilot == "sim":
        actions.append(
            Node(package="sim_uav", executable="sim_uav", name="sim_uav",
                 parameters=parameters("sim_uav", "sim_uav", "sim_uav"))
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in scenario)"),
        DeclareLaunchArgument("run_dir", default_value="runs/launch", description="output folder (MCAP, checkpoints)"),
        DeclareLaunchArgument("live", default_value="false",
                              description="true: Foxglove WebSocket server (live_view) on the mission's port, 8765"),
        OpaqueFunction(function=_nodes),
    ])
