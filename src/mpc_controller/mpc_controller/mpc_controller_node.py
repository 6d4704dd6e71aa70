"""mpc_controller: terrain-aware MPC of speed and height along the planner's route.

One node per UAV, in the UAV's namespace. Topics, lockstep and status: see
:mod:`mpc_controller.controller_node_base`; the algorithm: :mod:`mpc_controller.mpc`
and :mod:`mpc_controller.controller`. Parameters and defaults:
``config/mpc_controller.yaml``.
"""
from __future__ import annotations

import sys
from dataclasses import replace

from sar_common.ros.params import ParameterError, declare

from mpc_controller.controller import MpcTrackingController
from mpc_controller.controller_node_base import ControllerNodeBase, run
from mpc_controller.mpc import FORMULATIONS, QP_SOLVERS, MpcConfig


class MpcControllerNode(ControllerNodeBase):
    node_name = "mpc_controller"

    def make_controller(self) -> MpcTrackingController:
        steps = declare(self, "horizon_steps", self.uav.mpc_steps, "MPC horizon steps N", min_value=1, max_value=50)
        step = declare(self, "step_duration", self.uav.mpc_step_duration, "MPC step duration T [s]",
                       min_value=0.1, max_value=60.0)
        formulation = declare(self, "formulation", "qp",
                              "qp: speeds as decision variables (a QP); nlp: the paper's rho, phi (IPOPT)",
                              choices=list(FORMULATIONS))
        solver = declare(self, "solver", "daqp", "QP solver (daqp, qpoases, osqp, ipopt); nlp needs ipopt",
                         choices=list(QP_SOLVERS))
        try:
            config = MpcConfig(
                horizon_steps=steps,
                step_duration=step,
                substeps=declare(self, "substeps", 6, "terrain-constraint sub-points per MPC step",
                                 min_value=1, max_value=100),
                goal_height=self.goal_height,
                min_height=0.0,  # replaced by the search area's before the first setpoint (set_safety)
                plan_margin=declare(self, "plan_margin", 5.0, "soft clearance planned above the minimum [m]",
                                    min_value=0.0, max_value=100.0),
                terrain_slope=declare(self, "terrain_slope", 1.0, "slope of the terrain envelope [m/m]",
                                      min_value=0.05, max_value=100.0),
                weight_height=declare(self, "weight_height", 1.0, "objective weight: height goal tracking",
                                      min_value=0.0, max_value=1e6),
                weight_speed=declare(self, "weight_speed", 1.0, "objective weight: speed (toward v_max)",
                                     min_value=0.0, max_value=1e6),
                weight_smooth=declare(self, "weight_smooth", 0.05, "objective weight: velocity changes",
                                      min_value=0.0, max_value=1e6),
                weight_margin=declare(self, "weight_margin", 100.0, "objective weight: giving up the margin",
                                      min_value=0.0, max_value=1e9),
                formulation=formulation,
                solver=solver,
                solve_time_budget=declare(self, "solve_time_budget", 0.5,
                                          "wall-time budget of one MPC solve [s]; over it -> fallback",
                                          min_value=1e-3, max_value=60.0),
                terrain_iterations=declare(self, "terrain_iterations", 2,
                                           "re-solves with the terrain tangents at the new solution",
                                           min_value=0, max_value=20),
            )
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
        settings = replace(self.settings, replan_period=declare(
            self, "replan_period", 1.0,
            "MPC re-solve period [s of sim time]; 0 = every sim step (route changes and leaving the tube "
            "re-solve at once)", min_value=0.0, max_value=60.0))
        self.get_logger().info(f"MPC: N={config.horizon_steps} x T={config.step_duration:g} s, "
                               f"{config.formulation}/{config.solver}, budget {config.solve_time_budget * 1e3:.0f} ms")
        return MpcTrackingController(self.uav, config, settings, self.guard_horizon)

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
