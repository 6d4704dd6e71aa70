"""ros2 launch sar_mission onboard.launch.py uav:=uav0 peers:=10.0.0.1 [mission:=FILE] [run_dir:=DIR]

An aircraft's share of the mission (run_mission --role onboard --uav ID): its controller
(link-loss behaviour on), its detector when the mission runs one, its mavlink_bridge with
``autopilot: mavlink`` (the simulated vehicles, sim_uav, with the mission's first UAV),
and its flight log (onboard_recorder), every node with the radio link's Fast DDS profile
for ``peers`` (the ground station's and the other aircraft's addresses).
"""
import launch
import launch.actions
import launch.substitutions
import launch_ros.actions

from sar_mission.launch_roles import role_launch_description


def generate_launch_description() -> launch.LaunchDescription:
    return role_launch_description("onboard", launch, launch.actions, launch.substitutions, launch_ros.actions)
