"""The project's Fast DDS profile (``fastdds_profile.xml`` in this package: large
shared-memory segments, writer heartbeats every 0.1 s; the file says why), and the one rule
for using it: a process gets it unless the user already chose a profile of their own.
Fast DDS reads the variable when a process makes its first participant, so it is set in
the environment of the node processes, or in this process's before ``rclpy.init``. No rclpy here.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, MutableMapping

PROFILE_FILE = Path(__file__).resolve().parent / "fastdds_profile.xml"
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_profile(env: MutableMapping[str, str], profile: Path | str) -> None:
    """Point ``env`` at ``profile`` under both variable names (Fast DDS reads either)."""
    for key in PROFILE_VARIABLES:
        env[key] = str(profile)


def default_profile_variables(env: Mapping[str, str]) -> dict[str, str]:
    """The variables that give an environment like ``env`` the project's profile: none when
    it names a profile already (the user's choice stands), else :data:`PROFILE_FILE`'s."""
    if any(env.get(key) for key in PROFILE_VARIABLES):
        return {}
    return {PROFILE_VARIABLES[0]: str(PROFILE_FILE)}


def with_default_profile(env: MutableMapping[str, str]) -> bool:
    """Point ``env`` (e.g. ``os.environ``) at :data:`PROFILE_FILE` unless it names a profile
    already; True when it did."""
    missing = default_profile_variables(env)
    env.update(missing)
    return bool(missing)
