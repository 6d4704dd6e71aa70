"""Vehicle and camera presets from the paper's Tables 2 and 3.

Values are kept in the paper's units in ``config/presets.yaml`` and converted here
to SI (m/s, m/s^2, rad, rad/s) once, so the rest of the stack never sees degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import yaml

PRESETS_FILE = Path(__file__).resolve().parent / "presets.yaml"


@dataclass(frozen=True)
class UavLimits:
    """Kinematic limits of one multirotor (Table 2), SI units."""

    name: str
    incline_min: float           # [rad]
    incline_max: float           # [rad]
    horizontal_speed_min: float  # [m/s]
    horizontal_speed_max: float  # [m/s]
    vertical_speed_min: float    # [m/s], negative = descending
    vertical_speed_max: float    # [m/s]
    horizontal_accel_min: float  # [m/s^2], negative = braking
    horizontal_accel_max: float  # [m/s^2]
    vertical_accel_min: float    # [m/s^2]
    vertical_accel_max: float    # [m/s^2]
    yaw_rate_max: float          # [rad/s]
    mpc_steps: int
    mpc_step_duration: float     # [s]
    endurance: float             # typical flight time [s]

    @property
    def min_turn_radius(self) -> float:
        """Turning radius at full speed and full yaw rate [m]."""
        return self.horizontal_speed_max / self.yaw_rate_max


@dataclass(frozen=True)
class CameraSpec:
    """A nadir camera (Table 3). ``horizontal_fov`` spans the image width."""

    name: str
    horizontal_fov: float  # [rad] along image width (the larger of the paper's two FOVs)
    vertical_fov: float    # [rad] along image height
    image_width: int       # [px]
    image_height: int      # [px]
    capture_interval: float  # [s] between images

    def gsd_cm(self, height: float) -> tuple[float, float]:
        """(horizontal, vertical) ground sampling distance [cm/px] at a height [m] (eqs. 7, 8)."""
        h_gsd = 100.0 * 2.0 * height * math.tan(self.horizontal_fov / 2.0) / self.image_width
        v_gsd = 100.0 * 2.0 * height * math.tan(self.vertical_fov / 2.0) / self.image_height
        return h_gsd, v_gsd


@lru_cache(maxsize=None)
def _load(path: str) -> dict:
    with open(path, encoding="utf-8") as handle:
        data = yaml.safe_load(handle)
    if not isinstance(data, dict) or "uavs" not in data or "cameras" not in data:
        raise ValueError(f"{path}: expected top-level 'uavs' and 'cameras' mappings")
    return data


def uav_names(path: Path = PRESETS_FILE) -> list[str]:
    return sorted(_load(str(path))["uavs"])


def camera_names(path: Path = PRESETS_FILE) -> list[str]:
    return sorted(_load(str(path))["cameras"])


def uav_limits(name: str, path: Path = PRESETS_FILE) -> UavLimits:
    """Limits of a UAV preset, e.g. ``matrice_210_v2`` or ``mavic_2_enterprise_dual``."""
    uavs = _load(str(path))["uavs"]
    if name not in uavs:
        raise KeyError(f"unknown UAV preset {name!r}; known: {', '.join(sorted(uavs))}")
    p = uavs[name]
    deg = math.radians
    return UavLimits(
        name=name,
        incline_min=deg(p["incline_min_deg"]),
        incline_max=deg(p["incline_max_deg"]),
        horizontal_speed_min=float(p["horizontal_speed_min"]),
        horizontal_speed_max=float(p["horizontal_speed_max"]),
        vertical_speed_min=float(p["vertical_speed_min"]),
        vertical_speed_max=float(p["vertical_speed_max"]),
        horizontal_accel_min=float(p["horizontal_accel_min"]),
        horizontal_accel_max=float(p["horizontal_accel_max"]),
        vertical_accel_min=float(p["vertical_accel_min"]),
        vertical_accel_max=float(p["vertical_accel_max"]),
        yaw_rate_max=deg(p["yaw_rate_max_deg_s"]),
        mpc_steps=int(p["mpc_steps"]),
        mpc_step_duration=float(p["mpc_step_duration"]),
        endurance=float(p["endurance_s"]),
    )


def camera_spec(name: str, path: Path = PRESETS_FILE) -> CameraSpec:
    """A camera preset, e.g. ``zenmuse_x5s``, ``zenmuse_z30`` or ``mavic_2_enterprise_dual``."""
    cameras = _load(str(path))["cameras"]
    if name not in cameras:
        raise KeyError(f"unknown camera preset {name!r}; known: {', '.join(sorted(cameras))}")
    p = cameras[name]
    return CameraSpec(
        name=name,
        horizontal_fov=math.radians(p["horizontal_fov_deg"]),
        vertical_fov=math.radians(p["vertical_fov_deg"]),
        image_width=int(p["image_width"]),
        image_height=int(p["image_height"]),
        capture_interval=float(p["capture_interval_s"]),
    )
