"""The launch actions of one host's role (``ground.launch.py``, ``onboard.launch.py``) and of
the whole graph on one host (``search_mission.launch.py``, role ``all``).

The same graph and split as ``run_mission`` (mission_config.role_process_specs and
split_role_parameters), for real ROS 2 Jazzy installs. The launch classes are passed in,
so this module imports neither ``launch`` nor ``launch_ros``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

from sar_common.dds_profile import PROFILE_VARIABLES, default_profile_variables
from sar_mission.link_profile import write_link_profile
from sar_mission.mission_config import (
    ONBOARD_RECORDER,
    load_mission,
    node_parameters,
    process_parameters,
    role_process_specs,
    split_role_parameters,
)


def split_list(text: str) -> list[str]:
    """``"a, b"`` -> ``["a", "b"]`` (launch arguments are strings)."""
    return [item.strip() for item in text.split(",") if item.strip()]


def package_default_files(package: str, node_file: str) -> list[str]:
    """``[<share>/<package>/config/<node_file>.yaml]`` where installed, else ``[]``."""
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(package)) / "config" / f"{node_file}.yaml"
    return [str(path)] if path.exists() else []


def role_launch_description(role: str, launch: Any, actions: Any, substitutions: Any, launch_ros_actions: Any) -> Any:
    """The ``LaunchDescription`` of ``role`` (the modules ``launch``, ``launch.actions``,
    ``launch.substitutions``, ``launch_ros.actions`` passed in by the launch file)."""
    from sar_mission.mission_config import default_mission_path

    config = substitutions.LaunchConfiguration

    def nodes(context, *args, **kwargs):
        mission_file = config("mission").perform(context) or str(default_mission_path())
        run_dir = Path(config("run_dir").perform(context)).expanduser().resolve()
        peers = split_list(config("peers").perform(context))
        uavs = split_list(config("uav").perform(context)) if role == "onboard" else []
        return role_actions(mission_file, run_dir, role, uavs, peers, launch_ros_actions.Node,
                            actions.SetEnvironmentVariable, package_default_files)

    arguments = [
        actions.DeclareLaunchArgument("mission", default_value="", description="mission YAML (default: built-in)"),
        actions.DeclareLaunchArgument("run_dir", default_value=f"runs/{role}", description="output folder"),
        actions.DeclareLaunchArgument("peers", default_value="",
                                      description="the other hosts' addresses, comma separated (the link profile)"),
    ]
    if role == "onboard":
        arguments.append(actions.DeclareLaunchArgument(
            "uav", description="the aircraft (UAV ids, comma separated) this host carries"))
    return launch.LaunchDescription(arguments + [actions.OpaqueFunction(function=nodes)])


def role_actions(mission_file: str, run_dir: Path, role: str, uavs: list[str], peers: list[str],
                 node: Callable[..., Any], set_environment: Callable[..., Any] | None,
                 default_params: Callable[[str, str], list[str]], live: bool = False) -> list[Any]:
    """Environment actions for the link profile (with ``peers``; without, the project's
    profile unless the environment names one), then one ``node(...)`` per
    process of this host, parameters: package defaults < mission implied < ``nodes:``.
    The graph is mission_config's (:func:`role_process_specs`), the one the harness starts;
    ``live`` adds the Foxglove server whatever the mission says."""
    run_dir.mkdir(parents=True, exist_ok=True)
    config = load_mission(mission_file)
    config.live_view = config.live_view or live
    specs = role_process_specs(config, role, uavs or None)
    implied = node_parameters(config, run_dir, run_id=f"{config.name}-launch")
    split_role_parameters(config, implied, uavs if role == "onboard" else None)
    actions: list[Any] = []
    if peers:
        if set_environment is None:
            raise ValueError("peers need set_environment (the link profile goes into the environment)")
        profile = write_link_profile(run_dir / "fastdds_link.xml", peers)
        actions += [set_environment(key, str(profile))
                    for key in PROFILE_VARIABLES]
    elif set_environment is not None:
        # the harness's profile for its nodes (sar_common.dds_profile), unless the user chose one
        actions += [set_environment(key, value) for key, value in default_profile_variables(os.environ).items()]
    for spec in specs:
        kwargs = {}
        if spec.namespace:
            kwargs["namespace"] = spec.namespace.strip("/")
        actions.append(node(
            package=spec.package, executable=spec.executable,
            name=ONBOARD_RECORDER if spec.name == ONBOARD_RECORDER else spec.executable,
            parameters=default_params(spec.package, spec.config_file)
            + [process_parameters(config, implied, spec.name)],
            **kwargs))
    return actions
