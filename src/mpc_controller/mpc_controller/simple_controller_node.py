"""simple_controller: fixed height above terrain, constant speed, along the planner's route.

One node per UAV, in the UAV's namespace. Topics, lockstep and status: see
:mod:`mpc_controller.controller_node_base`; the algorithm:
:mod:`mpc_controller.simple_controller`. Parameters and defaults:
``config/simple_controller.yaml``.
"""
from __future__ import annotations

import sys

from sar_common.ros.params import ParameterError, declare

from mpc_controller.controller_node_base import ControllerNodeBase, run
from mpc_controller.simple_controller import SimpleConfig, SimpleController


class SimpleControllerNode(ControllerNodeBase):
    node_name = "simple_controller"

    def make_controller(self) -> SimpleController:
        cruise = declare(self, "cruise_speed", -1.0, "cruise speed [m/s]; < 0 = the vehicle's maximum",
                         min_value=-1.0, max_value=100.0)
        try:
            config = SimpleConfig(
                goal_height=self.goal_height,
                min_height=0.0,  # replaced by the search area's before the first setpoint (set_safety)
                cruise_speed=None if cruise < 0 else cruise,
                height_gain=declare(self, "height_gain", 0.5, "height P gain [1/s]", min_value=1e-3, max_value=100.0),
                lookahead_time=declare(self, "terrain_lookahead_time", 10.0,
                                       "route scanned ahead for rises [s at cruise speed]",
                                       min_value=0.0, max_value=600.0),
                clearance_margin=declare(self, "clearance_margin", 5.0, "clearance over the minimum for rises ahead [m]",
                                         min_value=0.0, max_value=100.0),
            )
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
        return SimpleController(self.uav, config, self.settings, self.guard_horizon)


def main(args: list[str] | None = None) -> int:
    return run(SimpleControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
