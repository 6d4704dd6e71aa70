"""Parameters of the controller nodes that belong to no algorithm's config (no rclpy):
the UAV, the lockstep, the safety guard's settings and the status period.

The algorithms' own parameters are fields of :class:`mpc_controller.controller.TrackingSettings`,
:class:`mpc_controller.mpc.MpcConfig`, :class:`mpc_controller.simple_controller.SimpleConfig`
and :class:`mpc_controller.link_loss.LinkLossSettings`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common import names
from sar_common.parameters import param
from sar_common.presets import uav_names


@dataclass(frozen=True)
class ControllerNodeConfig:
    """Parameters common to the MPC and the simple controller nodes."""

    # The node's namespace is the default (the node passes it).
    uav_id: str = field(default="uav0", metadata=param("UAV id (the node's namespace)"))
    uav_preset: str = field(default="matrice_210_v2", metadata=param(
        "sar_common.presets UAV name (Table 2)", choices=uav_names()))
    goal_height: float = field(default=55.0, metadata=param(
        "flight height goal above terrain [m]", min_value=0.0, max_value=1000.0))
    planning_period: float = field(default=1.0, metadata=param(
        "planner epoch [s sim time]; must match the planner's", min_value=1e-3, max_value=3600.0))
    lockstep: bool = field(default=True, metadata=param(
        "answer odometry only with a route covering its epoch (lockstep); "
        "false: answer every odometry at once with the latest route"))
    guard_horizon: float = field(default=0.5, metadata=param(
        "safety guard: time the setpoint is held before braking in its prediction [s]",
        min_value=0.0, max_value=10.0))
    geofence_margin: float = field(default=5.0, metadata=param(
        "safety guard: geofence inset [m]", min_value=0.0, max_value=1000.0))
    sim_step: float = field(default=0.1, metadata=param(
        "sim step [s], used until two odometry stamps give it", min_value=1e-3, max_value=10.0))
    status_every_n_steps: int = field(default=10, metadata=param(
        "publish controller/status every N steps (and on every mode change)", min_value=1, max_value=100000))
    link_catch_up_time: float = field(default=10.0, metadata=param(
        "after the link is back, wall seconds the planner has to catch up with the aircraft (the "
        "rediscovery of every endpoint and the held captures) before a new loss can be declared",
        min_value=0.0, max_value=600.0))

    def __post_init__(self) -> None:
        try:
            names.uav_namespace(self.uav_id)
        except ValueError as exc:
            raise ValueError(f"parameter 'uav_id': {exc}") from exc


@dataclass(frozen=True)
class MpcNodeConfig:
    """The MPC node's own parameters (the simple controller re-solves nothing)."""

    replan_period: float = field(default=1.0, metadata=param(
        "MPC re-solve period [s of sim time]; 0 = every sim step (route changes and leaving the tube "
        "re-solve at once)", min_value=0.0, max_value=60.0))


@dataclass(frozen=True)
class SimpleNodeConfig:
    """The simple controller node's own parameters."""

    cruise_speed: float = field(default=-1.0, metadata=param(
        "cruise speed [m/s]; < 0 = the vehicle's maximum", min_value=-1.0, max_value=100.0))
