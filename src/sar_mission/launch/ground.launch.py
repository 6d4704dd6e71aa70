"""ros2 launch sar_mission ground.launch.py peers:=10.0.0.2[,10.0.0.3] [mission:=FILE] [run_dir:=DIR]

The ground station's share of the mission (run_mission --role ground): mcap_recorder,
terrain_server, coverage_node and the planner, every node with the radio link's Fast DDS
profile (UDP between hosts, unicast discovery of ``peers``, the aircraft's addresses) written into
``run_dir``. Each aircraft runs onboard.launch.py. Without ``peers`` the nodes keep the
environment's DDS settings.
"""
import launch
import launch.actions
import launch.substitutions
import launch_ros.actions

from sar_mission.launch_roles import role_launch_description


def generate_launch_description() -> launch.LaunchDescription:
    return role_launch_description("ground", launch, launch.actions, launch.substitutions, launch_ros.actions)
