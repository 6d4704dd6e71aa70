"""Lawnmower (boustrophedon) planner node: the baseline survey, with the same lockstep and
the same per-UAV outputs as the HEDAC planner (reference heading and route; no potential).

When the search area (``names.SEARCH_AREA``, latched) arrives, the survey is laid out
over the flight area minus the no-fly zones (:mod:`hedac_planner.lawnmower`): lines along
the longest axis or ``line_angle``, spacing = across-track footprint width of the UAV's
camera at ``goal_height`` x (1 - ``side_overlap``), serpentine from the end nearest the
home point (the map origin). With several UAVs the area is split into bands, one per UAV,
balanced by area rate (spacing x maximum speed). At each epoch the route is the next
``route_horizon`` seconds of the pattern at full speed from the UAV's position (a UAV
off the pattern, e.g. just after take-off, first flies straight to where it left it); the
reference heading is the route's direction at the UAV. With ``repeat_pattern`` the pattern
is flown back in reverse when done, and so on.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from hedac_planner.lawnmower import LawnmowerPath, line_spacing, plan_lawnmower
from hedac_planner.planner_base import LockstepPlanner, UavState, run
from sar_common import names
from sar_common.presets import camera_spec
from sar_common.ros.params import ParameterError, declare

HOME = np.zeros(2)  # the map frame is anchored at the home point


def parse_line_angle(text: str) -> float | None:
    """'auto' -> None (longest axis); otherwise ENU degrees (0 = east, CCW) -> radians."""
    text = str(text).strip().lower()
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError as exc:
        raise ParameterError(f"parameter 'line_angle' must be 'auto' or an angle in degrees, got {text!r}") from exc
    if not math.isfinite(value):
        raise ParameterError(f"parameter 'line_angle' must be finite, got {text!r}")
    return math.radians(value)


class LawnmowerPlanner(LockstepPlanner):
    node_name = "lawnmower_planner"
    planner_label = "lawnmower"

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        cameras = list(declare(self, "camera_presets", ["zenmuse_x5s"], "sar_common.presets camera name per UAV id"))
        self.goal_height = declare(self, "goal_height", 55.0, "survey height above terrain [m]", min_value=1.0, max_value=1000.0)
        self.side_overlap = declare(
            self, "side_overlap", 0.2, "overlap of adjacent image strips across track [0..1)", min_value=0.0, max_value=0.95
        )
        self.line_angle = parse_line_angle(
            declare(self, "line_angle", "auto", "survey line direction: 'auto' (longest axis) or ENU degrees")
        )
        self.repeat_pattern = declare(self, "repeat_pattern", True, "fly the pattern back in reverse when it is done")
        if len(cameras) != len(self.uav_ids):
            raise ParameterError(f"parameter 'camera_presets' has {len(cameras)} entries for {len(self.uav_ids)} UAV ids")
        try:
            self.spacings = [line_spacing(camera_spec(c), self.goal_height, self.side_overlap) for c in cameras]
        except KeyError as exc:
            raise ParameterError(str(exc).strip('"')) from exc
        self.get_logger().info(
            "line spacing " + ", ".join(f"{u}: {s:.1f} m" for u, s in zip(self.uav_ids, self.spacings))
            + f" at {self.goal_height:g} m, side overlap {self.side_overlap:g}"
        )
        self._paths: dict[str, LawnmowerPath] = {}
        self._progress: dict[str, float] = {}

    def area_changed(self) -> None:
        rates = [s * self.limits[u].horizontal_speed_max for u, s in zip(self.uav_ids, self.spacings)]
        try:
            waypoints = plan_lawnmower(self.area, [], self.spacings, HOME, self.line_angle, rates)
        except ValueError as exc:
            self.get_logger().error(f"cannot lay out the survey: {exc}")
            self._paths = {}
            return
        self._paths = {u: LawnmowerPath(w, repeat=self.repeat_pattern) for u, w in zip(self.uav_ids, waypoints)}
        self._progress = {u: 0.0 for u in self.uav_ids}
        self.get_logger().info(
            "survey laid out: " + ", ".join(f"{u}: {len(w)} waypoints" for u, w in zip(self.uav_ids, waypoints))
        )

    def ready(self) -> bool:
        return bool(self._paths)

    def waiting_for(self) -> str:
        return f"the search area on {names.SEARCH_AREA}"

    def plan(self, epoch: int, t: float, states: dict[str, UavState]) -> None:
        for uav_id, state in states.items():
            speed = self.limits[uav_id].horizontal_speed_max
            # Progress may advance by what the UAV can fly in an epoch (twice, for margin).
            route, self._progress[uav_id] = self._paths[uav_id].route_ahead(
                state.x, state.y, self._progress[uav_id], speed * self.route_horizon,
                speed * self.route_step, 0.5 * self.spacings[self.uav_ids.index(uav_id)],
                max_advance=2.0 * speed * self.planning_period,
            )
            self.publish_reference(uav_id, t, float(route[0, 2]), (0.0, 0.0), route)


def main(args: list[str] | None = None) -> int:
    return run(LawnmowerPlanner, args)


if __name__ == "__main__":
    sys.exit(main())
