"""The MAVLink bridge node's own parameters (pure: no rclpy).

The protocol's are :class:`mavlink_bridge.session.SessionConfig`, the engage sequence's
:class:`mavlink_bridge.engage.EngageConfig`, the pre-arm checks'
:class:`mavlink_bridge.preflight.PreflightLimits`; these are the rest: the link, the guard,
what is published and how.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from typing import Any

from sar_common import names, presets
from sar_common.parameters import param

from mavlink_bridge.link import load_signing_key


@dataclass(frozen=True)
class BridgeConfig:
    uav_id: str = field(default="uav0", metadata=param("UAV id (namespace of its topics)"))
    connection_url: str = field(default="udpin:0.0.0.0:14540", metadata=param(
        "pymavlink URL: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, serial:/dev/X:BAUD"))
    baud: int = field(default=921600, metadata=param("serial baud rate (URLs without one)", min_value=1200))
    uav_preset: str = field(default="matrice_210_v2", metadata=param(
        "Table 2 limits for the guard", choices=presets.uav_names()))
    signing_key_file: str = field(default="", metadata=param("MAVLink 2 signing key file ('' = no signing)"))
    geofence_margin: float = field(default=5.0, metadata=param(
        "geofence shrunk by [m]", min_value=0.0, max_value=1000.0))
    # The bridge judges a setpoint on telemetry that crossed the link: the setpoint is held
    # for the horizon before braking, so it must cover the telemetry's age, the command's
    # latency and the autopilot's response (the time sync saw +0.45 and +0.65 s on a loaded
    # machine, where 0.5 s let the aircraft brake past the margin to the fence itself).
    guard_horizon: float = field(default=1.0, metadata=param(
        "guard look-ahead holding the setpoint [s]", min_value=0.0, max_value=10.0))
    require_limits: bool = field(default=True, metadata=param(
        "forward no setpoint before the search area and terrain are known"))
    auto_engage: bool = field(default=True, metadata=param("arm, take off and engage on the first setpoints"))
    autopilot_fence: bool = field(default=True, metadata=param(
        "upload the flight area and ceiling as the autopilot's geofence"))
    orientation: str = field(default="yaw", metadata=param(
        "base_link: heading only (as sim_uav) or full", choices=("yaw", "full")))
    publish_tf: bool = field(default=True, metadata=param("publish map -> <uav>/base_link on /tf"))
    # a token bucket, not "one period since the last": telemetry at about this rate
    # arrives with jitter, and the latter would pass only every other sample
    publish_rate: float = field(default=20.0, metadata=param(
        "max odom/pose rate [Hz] (0: every position)", min_value=0.0, max_value=200.0))
    status_period: float = field(default=0.5, metadata=param(
        "mavlink/status period [s]", min_value=0.05, max_value=10.0))
    camera_preset: str = field(default="zenmuse_x5s", metadata=param(
        "camera (Table 3) whose FOV and image size captures carry", choices=presets.camera_names()))
    captures_in_flight_only: bool = field(default=True, metadata=param(
        "publish no capture taken on the ground (not a search image)"))

    def __post_init__(self) -> None:
        try:
            names.uav_namespace(self.uav_id)
        except ValueError as exc:
            raise ValueError(f"parameter 'uav_id': {exc}") from None

    @property
    def camera(self) -> presets.CameraSpec:
        return presets.camera_spec(self.camera_preset)


def complete_session_config(cfg: Any, signing_key_file: str) -> Any:
    """``cfg`` (a :class:`mavlink_bridge.session.SessionConfig`) with the key of
    ``signing_key_file`` ('' = no signing), validated; ValueError naming the culprit."""
    if signing_key_file:
        try:
            cfg.signing_key = load_signing_key(signing_key_file)
        except (OSError, ValueError) as exc:
            raise ValueError(f"parameter 'signing_key_file': {exc}") from None
    try:
        cfg.validate()
    except ValueError as exc:
        raise ValueError(f"MAVLink parameters: {exc}") from None
    return cfg
