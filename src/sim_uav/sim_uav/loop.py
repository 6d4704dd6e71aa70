"""sim_uav's loop settings and the ground link's state (pure: no rclpy, no wall clock read).

:class:`LoopConfig` holds the node's parameters that are not the world's
(:class:`sim_uav.world.WorldConfig`, :class:`sim_uav.world.FleetParameters`): the waits of
the lockstep, the pacing, what is published. :class:`GroundLink` decides when a silent
coverage node means the ground is unreachable and how fast simulated time runs meanwhile
(docs/ARCHITECTURE.md, "Simulated time and lockstep"); the node passes it wall times.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common.parameters import param

NS = 1_000_000_000


@dataclass(frozen=True)
class LoopConfig:
    """sim_uav's parameters of its loop (same names)."""

    lockstep_timeout: float = field(default=10.0, metadata=param(
        "longest wait for a setpoint or a coverage acknowledgement [wall s]", min_value=1e-3, max_value=3600.0))
    startup_timeout: float = field(default=30.0, metadata=param(
        "longest wait for the controllers to appear before the first step [wall s]", min_value=0.0, max_value=3600.0))
    real_time_factor: float = field(default=0.0, metadata=param(
        "pace of the free-running sim (lockstep false): 0 = as fast as possible", min_value=0.0, max_value=1e6))
    max_sim_time: float = field(default=0.0, metadata=param(
        "stop after this simulated time [s] (0: unlimited)", min_value=0.0, max_value=1e7))
    wait_for_coverage_ack: bool = field(default=True, metadata=param(
        "after each capture wait until /search/status acknowledges it"))
    ground_link_timeout: float = field(default=0.0, metadata=param(
        "wall seconds of /search/status silence, while an acknowledgement is awaited, that mean the ground is "
        "unreachable (then only the local lockstep); 0 = off", min_value=0.0, max_value=600.0))
    ground_link_loss_real_time_factor: float = field(default=1.0, metadata=param(
        "pace of simulated time while the ground is unreachable (a cut of so many wall seconds lasts as long in "
        "flight); 0 = as fast as possible", min_value=0.0, max_value=1000.0))
    publish_tf: bool = field(default=True, metadata=param("publish /tf and /tf_static"))
    publish_images: bool = field(default=False, metadata=param(
        "render and publish camera/image_raw + camera_info at each capture"))
    image_downscale: float = field(default=8.0, metadata=param(
        "rendered resolution = camera preset's / this (same FOV, GSD x this)", min_value=1.0, max_value=256.0))
    wait_for_image_subscriber: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for a node of this name to subscribe to every UAV's images "
        "('' = do not wait)"))
    wait_for_recorder: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for a node of this name to subscribe to the clock and every "
        "UAV's odometry, pose and captures, so that a recording starts with step 0 ('' = do not wait)"))
    # the odometry of a step is volatile: a lockstep reader matched after step 0 would miss it
    # and the lockstep would time out, so the first step waits for each of these nodes
    wait_for_odometry_readers: str = field(default="", metadata=param(
        "before the first step, wait (startup_timeout) for nodes of these names (comma separated, e.g. the planner "
        "and the controller) to subscribe to every UAV's odometry ('' = only for some subscriber)"))

    @property
    def max_ns(self) -> int:
        """``max_sim_time`` in integer nanoseconds (0: unlimited)."""
        return int(round(self.max_sim_time * NS))

    @property
    def odometry_readers(self) -> list[str]:
        return [name.strip() for name in self.wait_for_odometry_readers.split(",") if name.strip()]


class GroundLink:
    """Whether the ground (the coverage node's ``/search/status``) is reachable.

    Lost: an acknowledgement is awaited while the status, heard before, has been silent for
    ``timeout`` wall seconds (0: never lost; a ground never heard is not lost, since across
    hosts discovery alone can take seconds). Restored: the first status heard again.
    """

    def __init__(self, timeout: float, loss_real_time_factor: float) -> None:
        self.timeout = timeout
        self.loss_rtf = loss_real_time_factor
        self.lost = False
        self.status_wall: float | None = None  # [wall s] last status; None: not heard yet
        self._lost_wall, self._lost_ns = 0.0, 0

    def heard(self, wall: float) -> bool:
        """A status came at ``wall``; whether that restored a lost link."""
        self.status_wall = wall
        restored, self.lost = self.lost, False
        return restored

    def silence(self, wall: float) -> float:
        """Wall seconds since the last status (inf if never heard)."""
        return float("inf") if self.status_wall is None else wall - self.status_wall

    def check_lost(self, wall: float, now_ns: int) -> bool:
        """While an acknowledgement is awaited at ``wall`` (sim time ``now_ns``): whether the
        link is lost now (it then stays lost until :meth:`heard`)."""
        if self.timeout > 0.0 and self.status_wall is not None and wall - self.status_wall >= self.timeout:
            self.lost = True
            self._lost_wall, self._lost_ns = wall, now_ns
            return True
        return False

    def pace_target(self, now_ns: int) -> float | None:
        """While lost: the wall time simulated time ``now_ns`` may be reached at
        (``ground_link_loss_real_time_factor``); None when not paced."""
        if not self.lost or self.loss_rtf <= 0.0:
            return None
        return self._lost_wall + (now_ns - self._lost_ns) / NS / self.loss_rtf
