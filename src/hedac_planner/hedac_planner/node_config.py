"""Parameters of the planner nodes (no rclpy): those both planners share, the HEDAC's and
the lawnmower's, each a field of one config dataclass."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from sar_common import names
from sar_common.parameters import param
from sar_common.presets import uav_limits

from hedac_planner.hedac import DEFAULT_ALPHA, DEFAULT_BETA, METHODS


@dataclass(frozen=True)
class PlannerNodeConfig:
    """Parameters of both planner nodes: the UAVs, the epochs and the published route."""

    uav_ids: tuple[str, ...] = field(default=("uav0",), metadata=param("UAV ids (namespaces) to plan for"))
    uav_presets: tuple[str, ...] = field(default=("matrice_210_v2",), metadata=param(
        "sar_common.presets UAV name per UAV id"))
    planning_period: float = field(default=1.0, metadata=param(
        "planning epoch [s of sim time]", min_value=1e-3, max_value=3600.0))
    route_horizon: float = field(default=30.0, metadata=param(
        "duration of the published route at full speed [s]", min_value=1.0, max_value=3600.0))
    route_step: float = field(default=0.5, metadata=param(
        "time between route points at full speed [s]", min_value=0.01, max_value=10.0))
    lockstep: bool = field(default=True, metadata=param(
        "plan on the poses at epoch boundaries (lockstep; planning_period a multiple of the simulator's "
        "pose_period); false: on a timer with the latest pose"))

    def __post_init__(self) -> None:
        if not self.uav_ids:
            raise ValueError("parameter 'uav_ids' is empty")
        if len(self.uav_presets) != len(self.uav_ids):
            raise ValueError(f"parameter 'uav_presets' has {len(self.uav_presets)} entries for "
                             f"{len(self.uav_ids)} UAV ids {list(self.uav_ids)}")
        for uav_id in self.uav_ids:
            names.uav_namespace(uav_id)
        for preset in self.uav_presets:
            try:
                uav_limits(preset)
            except KeyError as exc:
                raise ValueError(str(exc).strip('"')) from exc


@dataclass(frozen=True)
class HedacNodeConfig:
    """The HEDAC planner's parameters (eq. 5: alpha laplace(u) = beta u - m)."""

    alpha: float = field(default=DEFAULT_ALPHA, metadata=param(
        "HEDAC alpha [m^2]: diffusion length L = sqrt(alpha/beta)", min_value=0.0))
    beta: float = field(default=DEFAULT_BETA, metadata=param(
        "HEDAC beta [1]: scales u = m/beta smoothed over L", min_value=0.0))
    planning_resolution: float = field(default=10.0, metadata=param(
        "cell size of the planning grid [m]", min_value=0.1, max_value=1000.0))
    solver_method: str = field(default="auto", metadata=param(
        "HEDAC solver: auto | dct | splu | pcg", choices=METHODS))
    density_wait_timeout: float = field(default=5.0, metadata=param(
        "wall seconds to wait for an m that includes every capture up to the epoch", min_value=0.0))

    def __post_init__(self) -> None:
        for name in ("alpha", "beta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"parameter '{name}' must be finite and > 0, got {value}")


@dataclass(frozen=True)
class LawnmowerNodeConfig:
    """The lawnmower planner's parameters; the per-UAV lists hold one entry per UAV id or
    one for all (checked by the node, which knows the UAV ids)."""

    camera_presets: tuple[str, ...] = field(default=("zenmuse_x5s",), metadata=param(
        "sar_common.presets camera name per UAV id"))
    goal_heights: tuple[float, ...] = field(default=(55.0,), metadata=param(
        "survey height above terrain per UAV id [m]"))
    side_overlap: float = field(default=0.2, metadata=param(
        "overlap of adjacent image strips across track [0..1)", min_value=0.0, max_value=0.95))
    line_angle: str = field(default="auto", metadata=param(
        "survey line direction: 'auto' (longest axis) or ENU degrees"))
    repeat_pattern: bool = field(default=True, metadata=param("fly the pattern back in reverse when it is done"))
    geofence_margin: float = field(default=5.0, metadata=param(
        "the safety guard's geofence inset [m]", min_value=0.0, max_value=1000.0))
    fence_clearance: float = field(default=10.0, metadata=param(
        "survey lines stay this far inside the guard's inset fence [m]", min_value=0.0, max_value=1000.0))
    reach_factor: float = field(default=2.0, metadata=param(
        "time bound to reach a survey point, x straight flight", min_value=1.0, max_value=100.0))
    reach_slack: float = field(default=30.0, metadata=param(
        "added to the time bound to reach a survey point [s]", min_value=0.0, max_value=3600.0))
