"""mpc_controller: terrain-aware MPC of speed and height along the planner's route.

One node per UAV, in the UAV's namespace. Topics, lockstep and status: see
:mod:`mpc_controller.controller_node_base`; the algorithm: :mod:`mpc_controller.mpc`
and :mod:`mpc_controller.controller`. Parameters and defaults:
``config/mpc_controller.yaml``.
"""
from __future__ import annotations

import sys
from dataclasses import replace

from sar_common.ros.params import declare_dataclass

from mpc_controller.controller import MpcTrackingController
from mpc_controller.controller_node_base import ControllerNodeBase, run
from mpc_controller.mpc import MpcConfig
from mpc_controller.node_config import MpcNodeConfig


class MpcControllerNode(ControllerNodeBase):
    node_name = "mpc_controller"
    parameter_schemas = ControllerNodeBase.parameter_schemas + ((MpcConfig, ""), (MpcNodeConfig, ""))

    def make_controller(self) -> MpcTrackingController:
        # The horizon defaults to the UAV preset's (Table 2); the minimum height is replaced by
        # the search area's before the first setpoint (set_safety).
        preset = {"horizon_steps": self.uav.mpc_steps, "step_duration": self.uav.mpc_step_duration}
        config: MpcConfig = declare_dataclass(
            self, MpcConfig, defaults=preset, goal_height=self.node_config.goal_height, min_height=0.0)
        own: MpcNodeConfig = declare_dataclass(self, MpcNodeConfig)
        settings = replace(self.settings, replan_period=own.replan_period)
        self.get_logger().info(f"MPC: N={config.horizon_steps} x T={config.step_duration:g} s, "
                               f"{config.formulation}/{config.solver}, budget {config.solve_time_budget * 1e3:.0f} ms")
        return MpcTrackingController(self.uav, config, settings, self.node_config.guard_horizon)

    def status_values(self) -> list[tuple[str, str]]:
        cfg = self.controller.config
        plan = self.controller.plan
        values = [("solver", f"{cfg.formulation}/{cfg.solver}")]
        if plan is not None:
            values += [("plan_speed", f"{plan.v_h[1]:.2f}"), ("plan_climb", f"{plan.v_z[1]:.2f}"),
                       ("plan_slack", f"{plan.slack:.2f}"), ("plan_min_clearance", f"{plan.min_clearance:.2f}")]
        return values


def main(args: list[str] | None = None) -> int:
    return run(MpcControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
