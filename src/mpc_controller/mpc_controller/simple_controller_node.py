"""simple_controller: fixed height above terrain, constant speed, along the planner's route.

One node per UAV, in the UAV's namespace. Topics, lockstep and status: see
:mod:`mpc_controller.controller_node_base`; the algorithm:
:mod:`mpc_controller.simple_controller`. Parameters and defaults:
``config/simple_controller.yaml``.
"""
from __future__ import annotations

import sys

from sar_common.ros.params import declare_dataclass

from mpc_controller.controller_node_base import ControllerNodeBase, run
from mpc_controller.node_config import SimpleNodeConfig
from mpc_controller.simple_controller import SimpleConfig, SimpleController


class SimpleControllerNode(ControllerNodeBase):
    node_name = "simple_controller"
    parameter_schemas = ControllerNodeBase.parameter_schemas + ((SimpleConfig, ""), (SimpleNodeConfig, ""))

    def make_controller(self) -> SimpleController:
        cruise = declare_dataclass(self, SimpleNodeConfig).cruise_speed
        # The minimum height is replaced by the search area's before the first setpoint (set_safety).
        config = declare_dataclass(self, SimpleConfig, goal_height=self.node_config.goal_height, min_height=0.0,
                                   cruise_speed=None if cruise < 0 else cruise)
        return SimpleController(self.uav, config, self.settings, self.node_config.guard_horizon)


def main(args: list[str] | None = None) -> int:
    return run(SimpleControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
