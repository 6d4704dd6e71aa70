"""HEDAC planner node: potential u from the undetected density m (eqs. 5-6), and per UAV
the reference heading and the route predicted with the turning law.

The planner owns the turning law (see :mod:`hedac_planner.route`): at each epoch it
publishes, per UAV, the heading = direction of grad u at the UAV, and the ground route
for the next ``route_horizon`` seconds obtained by stepping the law at the UAV's maximum
horizontal speed and yaw rate (Table 2 preset). The controllers track that route and
choose speed and climb along it.

Inputs: ``names.UNDETECTED_DENSITY`` (RasterField m, NaN outside the domain; ``qos.LATEST``,
so the coverage node must offer a transient-local profile), ``names.SEARCH_AREA``
(latched: flight area and no-fly zones, which are removed from the domain too) and per
UAV ``names.POSE``. The domain is the set of planning cells where m is not NaN (and,
once the search area is known, whose centre lies in the flight area outside no-fly
zones). The solver is built when the first m arrives and rebuilt only when the planning
grid or the domain changes; u is recomputed only when a new m arrived.

Lockstep: the plan for epoch ``t`` (a multiple of ``planning_period``) is made when the
pose stamped ``t`` has arrived from every UAV and the latest m accounts for every image
captured up to ``t``: the node counts the UAVs' ``camera/capture`` events (small messages
the simulator sends a full acknowledgement round trip before the pose) and waits for
an m whose ``revision`` (= images the coverage node processed) reaches that count. Without
this the large m could arrive after the pose and the plan would depend on DDS timing.
After ``density_wait_timeout`` wall seconds it plans with the m it has and logs a warning.
Before the first m the node publishes nothing (logged once).
``names.POTENTIAL`` (RasterField 'potential', revision = epoch, stamp = t) is published at
each epoch where u was recomputed.
"""
from __future__ import annotations

import bisect
import math
import sys
import time
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from sar_interfaces.msg import CameraCapture, RasterField

from hedac_planner.node_config import HedacNodeConfig
from hedac_planner.planner_base import LockstepPlanner, UavState, run
from hedac_planner.potential import HedacPotential
from sar_common import cdr, names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.ros import qos
from sar_common.ros.conversions import raster_to_msg, seconds_to_time, take_message, take_raster, time_to_seconds
from sar_common.ros.params import declare_dataclass


class HedacPlanner(LockstepPlanner):
    node_name = "hedac_planner"
    planner_label = "hedac"
    parameter_schemas = LockstepPlanner.parameter_schemas + ((HedacNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        c: HedacNodeConfig = declare_dataclass(self, HedacNodeConfig)
        self.density_wait_timeout = c.density_wait_timeout
        self.get_logger().info(
            f"HEDAC alpha {c.alpha:g} m^2, beta {c.beta:g}: diffusion length L = "
            f"{math.sqrt(c.alpha / c.beta):.1f} m; planning cells {c.planning_resolution:g} m; "
            f"UAVs {', '.join(self.uav_ids)}"
        )
        # The latest valid density: grid, values, units, anchor.
        self._m: tuple[GridSpec, np.ndarray, str, GeoAnchor] | None = None
        self._m_count = 0        # valid densities received
        self._m_solved = 0       # the density count that u was computed from
        self._potential = HedacPotential(c.alpha, c.beta, c.planning_resolution, c.solver_method)
        self._m_revision = -1
        self._capture_stamps: list[float] = []  # sorted capture times of all UAVs
        self._waiting_since: float | None = None
        self.stale_plans = 0
        self._captures_seen: set[tuple[str, int]] = set()
        # Wall-clock timer: while waiting for a late m, sim time does not move.
        self.create_timer(0.25, self._recheck, clock=Clock(clock_type=ClockType.STEADY_TIME))
        for uav_id in self.uav_ids:
            self.create_subscription(
                CameraCapture, names.uav_topic(uav_id, names.CAMERA_CAPTURE), self._on_capture, qos.CAPTURES,
                event_callbacks=self.qos_events,
            )
        self._potential_pub = self.create_publisher(RasterField, names.POTENTIAL, qos.LATEST)
        self.create_subscription(  # raw: decoded by sar_common.cdr (an eighth of rclpy's conversion)
            RasterField, names.UNDETECTED_DENSITY, self._on_density, qos.LATEST, event_callbacks=self.qos_events,
            raw=True,
        )

    # --- inputs ----------------------------------------------------------------------
    def _on_density(self, data: bytes) -> None:
        msg = take_message(data, cdr.RASTER_FIELD, self.get_logger(), f"ignoring a density on {names.UNDETECTED_DENSITY}")
        if msg is None:
            return
        if take_raster(msg, lambda grid, m, anchor: self._set_density(grid, m, anchor, msg),
                       self.get_logger(), f"density on {names.UNDETECTED_DENSITY}") is not None:
            self.try_plan()

    def _set_density(self, grid: GridSpec, m: np.ndarray, anchor: GeoAnchor, msg: Any) -> None:
        if np.isinf(m).any():
            raise ValueError("infinite values")
        self._m = (grid, m, msg.units, anchor)
        self._m_count += 1
        self._m_revision = int(msg.revision)

    def _on_capture(self, msg: CameraCapture) -> None:
        key = (msg.uav_id, int(msg.sequence))
        if key in self._captures_seen:  # redelivered after a link cut (transient local): counted once
            return
        self._captures_seen.add(key)
        bisect.insort(self._capture_stamps, time_to_seconds(msg.header.stamp))
        self.try_plan()

    def _captures_until(self, t: float) -> int:
        return bisect.bisect_right(self._capture_stamps, t + 1e-9)

    def area_changed(self) -> None:
        self._potential.set_area(self.area)
        self._m_solved = -1  # the domain may change: recompute u at the next epoch

    def ready(self) -> bool:
        if self._m is None:
            return False
        epoch = self.gate.unplanned()
        needed = self._captures_until(self.gate.time_of(epoch)) if epoch is not None else 0
        if self._m_revision >= needed:
            self._waiting_since = None
            return True
        now = time.monotonic()
        if self._waiting_since is None:
            self._waiting_since = now
            return False
        if now - self._waiting_since < self.density_wait_timeout:
            return False
        self.stale_plans += 1
        self.get_logger().warning(
            f"planning epoch {epoch} with m revision {self._m_revision} although {needed} images were "
            f"captured: the coverage node is late (stale plans so far: {self.stale_plans})",
            throttle_duration_sec=10.0,
        )
        self._waiting_since = None
        return True

    def _recheck(self) -> None:
        if self._waiting_since is not None:
            self.try_plan()

    def waiting_for(self) -> str:
        return f"the first undetected density on {names.UNDETECTED_DENSITY}"

    # --- planning --------------------------------------------------------------------
    def _update_potential(self) -> bool:
        """Recompute u if a new m arrived; True when it was recomputed."""
        potential = self._potential
        if self._m_solved == self._m_count and potential.u is not None:
            return False
        if potential.update(*self._m[:2]):
            solver = potential.solver
            self.get_logger().info(
                f"HEDAC solver ({solver.method}) on {solver.grid.width} x {solver.grid.height} cells of "
                f"{solver.grid.resolution:g} m, {int(solver.mask.sum())} in the domain"
            )
        self._m_solved = self._m_count
        return True

    def plan(self, epoch: int, t: float, states: dict[str, UavState]) -> None:
        potential = self._potential
        if self._update_potential():
            msg = raster_to_msg(
                potential.solver.grid, potential.u, "potential", *self._m[2:],
                stamp=seconds_to_time(t), revision=epoch,
            )
            self._potential_pub.publish(msg)
        references = potential.references({u: (s.x, s.y, s.yaw) for u, s in states.items()}, self.limits,
                                          self.route_step, self.route_steps())
        for uav_id, ref in references.items():
            self.publish_reference(uav_id, t, ref.heading, ref.gradient, ref.route)


def main(args: list[str] | None = None) -> int:
    return run(HedacPlanner, args)


if __name__ == "__main__":
    sys.exit(main())
