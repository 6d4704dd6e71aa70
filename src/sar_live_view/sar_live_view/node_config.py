"""Parameters of the live_view and viz_node nodes (no rclpy)."""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common import names
from sar_common.parameters import param


@dataclass(frozen=True)
class LiveViewConfig:
    """The Foxglove WebSocket server, the topics it offers and its queues."""

    host: str = field(default="0.0.0.0", metadata=param(
        "address to listen on (0.0.0.0: every interface, as foxglove_bridge)"))
    port: int = field(default=8765, metadata=param(
        "WebSocket port (0: any free port; the log and the status say which)", min_value=0, max_value=65535))
    # An empty list on the command line or in YAML arrives as "not set" (None).
    topics_include: tuple[str, ...] | None = field(default=(".*",), metadata=param(
        "regexes (full match) of topics to offer; [''] = all"))
    topics_exclude: tuple[str, ...] | None = field(default=("/parameter_events",), metadata=param(
        "regexes (full match) never offered"))
    client_queue: int = field(default=200, metadata=param(
        "messages queued per client before the oldest is dropped", min_value=1, max_value=100000))
    sdk_backlog: int = field(default=64, metadata=param(
        "messages the SDK buffers per client on top of the queue", min_value=1, max_value=100000))
    qos_depth: int = field(default=10, metadata=param(
        "keep-last depth of each forwarding subscription", min_value=1, max_value=10000))
    discovery_period: float = field(default=0.5, metadata=param(
        "wall s between topic discovery polls", min_value=0.05, max_value=10.0))
    status_period: float = field(default=1.0, metadata=param(
        "wall s between status messages", min_value=0.1, max_value=60.0))
    latched_cache: int = field(default=1, metadata=param(
        "last samples of a latched topic given to late clients", min_value=1, max_value=100))


@dataclass(frozen=True)
class VizConfig:
    """What the viz node shows and how often."""

    uav_ids: tuple[str, ...] = field(default=("uav0",), metadata=param(
        "UAVs whose odometry, routes and detections to show"))
    rate_hz: float = field(default=1.0, metadata=param(
        "grids and markers per wall second, at most", min_value=0.05, max_value=50.0))
    fix_period: float = field(default=0.5, metadata=param(
        "simulated s between NavSatFix messages of a UAV", min_value=0.0, max_value=60.0))
    marker_height: float = field(default=0.0, metadata=param(
        "z [m, map] of the area outlines", min_value=-1e4, max_value=1e4))
    trajectory_period: float = field(default=1.0, metadata=param(
        "simulated s between trajectory points", min_value=0.0, max_value=60.0))

    def __post_init__(self) -> None:
        for uav_id in self.uav_ids:
            names.uav_namespace(uav_id)  # refuses a bad id clearly
