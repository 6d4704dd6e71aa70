"""Lawnmower (boustrophedon) planner node: the baseline survey, with the same lockstep and
the same per-UAV outputs as the HEDAC planner (reference heading and route; no potential).

When the search area (``names.SEARCH_AREA``, latched) arrives, the survey is laid out
(:class:`hedac_planner.lawnmower.LawnmowerSurvey`) over the search zones it carries (the
whole flyable area when it has none), inside the fence as the controllers' safety guard
shrinks it (``geofence_margin``, the controllers' value; no-fly zones grown by it), and
``fence_clearance`` further in, where the guard does not brake a UAV turning at a line end: per
zone serpentine lines along its longest axis or ``line_angle``, zones one after the other
from the nearest; line spacing = across-track footprint width of each UAV's camera at its
goal height (``goal_heights``, one per UAV, as the controllers fly) x (1 - ``side_overlap``).
With several UAVs every zone is split into bands, one per UAV, balanced by area rate
(spacing x maximum speed). At each epoch the route is the next ``route_horizon`` seconds of
the pattern at full speed from the UAV's position (a UAV off the pattern, e.g. just after
take-off, first flies straight to where it left it); the reference heading is the route's
direction at the UAV. A survey point the UAV does not reach within ``reach_factor`` x the
straight flight time + ``reach_slack`` seconds is skipped with a warning. With
``repeat_pattern`` the pattern is flown back in reverse when done, and so on.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from hedac_planner.lawnmower import LawnmowerPath, LawnmowerSurvey, line_spacing, parse_line_angle, per_uav
from hedac_planner.node_config import LawnmowerNodeConfig
from hedac_planner.planner_base import LockstepPlanner, UavState, run
from sar_common import names
from sar_common.presets import camera_spec
from sar_common.ros.params import ParameterError, declare_dataclass

HOME = np.zeros(2)  # the map frame is anchored at the home point


class LawnmowerPlanner(LockstepPlanner):
    node_name = "lawnmower_planner"
    planner_label = "lawnmower"
    parameter_schemas = LockstepPlanner.parameter_schemas + ((LawnmowerNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        n = len(self.uav_ids)
        self.config: LawnmowerNodeConfig = declare_dataclass(self, LawnmowerNodeConfig)
        c = self.config
        cameras, heights = list(c.camera_presets), [float(h) for h in c.goal_heights]
        try:
            self.line_angle = parse_line_angle(c.line_angle)
            cameras, heights = per_uav("camera_presets", cameras, n), per_uav("goal_heights", heights, n)
            if not all(math.isfinite(h) and 1.0 <= h <= 1000.0 for h in heights):
                raise ValueError(f"parameter 'goal_heights' must be in [1, 1000] m, got {heights}")
            self.spacings = [line_spacing(camera_spec(cam), h, c.side_overlap) for cam, h in zip(cameras, heights)]
        except (KeyError, ValueError) as exc:
            raise ParameterError(str(exc).strip('"')) from exc
        self.get_logger().info(
            "line spacing " + ", ".join(f"{u}: {s:.1f} m at {h:g} m" for u, s, h in zip(self.uav_ids, self.spacings, heights))
            + f", side overlap {c.side_overlap:g}"
        )
        self._survey: LawnmowerSurvey | None = None

    def area_changed(self) -> None:
        c = self.config
        try:
            self._survey = LawnmowerSurvey(
                self.uav_ids, self.spacings, [self.limits[u].horizontal_speed_max for u in self.uav_ids],
                self.flight_area, self.no_fly_zones, self.zones, c.geofence_margin, self.line_angle,
                c.repeat_pattern, c.reach_factor, c.reach_slack, HOME, c.fence_clearance,
            )
        except ValueError as exc:
            self.get_logger().error(f"cannot lay out the survey: {exc}")
            self._survey = None
            return
        self.get_logger().info(
            f"survey laid out over {len(self.zones) or 'no'} zone(s) (none: the flight area): "
            + ", ".join(f"{u}: {len(w)} waypoints, {LawnmowerPath(w, repeat=False).length / 1e3:.1f} km"
                        for u, w in self._survey.waypoints.items())
        )

    def ready(self) -> bool:
        return self._survey is not None

    def waiting_for(self) -> str:
        return f"the search area on {names.SEARCH_AREA}"

    def plan(self, epoch: int, t: float, states: dict[str, UavState]) -> None:
        routes, warnings = self._survey.routes(t, {u: (s.x, s.y) for u, s in states.items()}, self.route_horizon,
                                               self.route_step, self.planning_period)
        for warning in warnings:
            self.get_logger().warning(warning)
        for uav_id, route in routes.items():
            self.publish_reference(uav_id, t, float(route[0, 2]), (0.0, 0.0), route)


def main(args: list[str] | None = None) -> int:
    return run(LawnmowerPlanner, args)


if __name__ == "__main__":
    sys.exit(main())
