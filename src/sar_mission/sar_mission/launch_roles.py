"""The launch actions of one host's role (``ground.launch.py``, ``onboard.launch.py``).

The same split as ``run_mission --role`` (mission_config.role_process_specs and
split_role_parameters), for real ROS 2 Jazzy installs. The launch classes are passed in,
so this module imports neither ``launch`` nor ``launch_ros``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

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


def role_actions(mission_file: str, run_dir: Path, role: str, uavs: list[str], peers: list[str],
                 node: Callable[..., Any], set_environment: Callable[..., Any],
                 default_params: Callable[[str, str], list[str]]) -> list[Any]:
    """Environment actions for the link profile (with ``peers``), then one ``node(...)`` per
    process of this host, parameters: package defaults < mission implied < ``nodes:``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    config = load_mission(mission_file)
    specs = role_process_specs(config, role, uavs or None)
    implied = node_parameters(config, run_dir, run_id=f"{config.name}-launch")
    split_role_parameters(config, implied, uavs if role == "onboard" else None)
    actions: list[Any] = []
    if peers:
        profile = write_link_profile(run_dir / "fastdds_link.xml", peers)
        actions += [set_environment(key, str(profile))
                    for key in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")]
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
