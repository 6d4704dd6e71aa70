"""Terrain-aware MPC of speed and height along the planner's route (paper section 3.2).

The horizontal path is fixed by the planner; the MPC chooses, over ``N`` steps of ``T``
seconds, the horizontal speed along the route ``v_h`` and the vertical speed ``v_z``
(equivalently the paper's velocity intensity ``rho`` and incline ``phi``:
``v_h = rho cos phi``, ``v_z = rho sin phi``). The yaw rate is not optimised: it follows
the route heading (see :mod:`route_tracking`).

Model. Node velocities ``v_0..v_N`` (``v_0`` = the velocity currently commanded) are
joined linearly in time, so the acceleration is constant within a step and the
acceleration limits are exact. Distance ``s(t)`` along the route and height ``z(t)``
are the exact integrals (piecewise quadratic), evaluated at ``M`` sub-points per step.

Objective (to minimise): height tracking at the sub-points, speed tracking of
``v_h,max`` at the nodes ("maximise speed"), smoothness of the velocity changes, and a
penalty on the use of the clearance margin. The height reference is ``goal_height``
above the terrain, raised ahead of rises and behind drops no steeper than the climb and
descent gradients flyable at full speed (:meth:`TerrainProfile.flyable_reference`):
tracking the raw terrain would make climbing early look as costly as stopping, and the
optimum would be to stop in front of every ridge.

Terrain constraint (hard ``h_min`` along the whole predicted route). The terrain along
the route ahead is sampled at most half a DEM cell apart (over a corridor), dilated by
the longest distance flown between two sub-points (so a sub-point's bound covers both
neighbouring sub-intervals, on which z is linear to within centimetres, and no ridge
between sub-points is cut) and wrapped in a ``terrain_slope``-Lipschitz upper envelope
``E(s)`` (:class:`route_tracking.TerrainEnvelope`). ``z_i >= E(s_i) + h_min`` couples
height and distance, so the MPC can trade speed for height; it is not convex, but its
tangents at a guessed ``s_i`` (three linear constraints) are conservative and exact at
the guess: every solution of the QP clears the terrain wherever its ``s_i`` lands.
The first guesses are the previous plan and full acceleration (the better solution is
kept), then, if neither is feasible, holding the speed and braking to 60, 30 and 0 %
of it (the last is the least demanding one); the problem is then re-solved with
tangents at the new solution (a convex-concave procedure: each iterate stays safe, the
cost does not increase). A final check against the raw profile makes the guarantee
independent of this reasoning. ``h_min`` is hard; a further ``plan_margin`` on top of
it is soft (one slack variable), absorbing tracking lag without making the problem
infeasible.

Formulations. With ``v_h, v_z`` as decision variables everything above is linear and
the objective quadratic: a small dense QP (``formulation='qp'``, solved by DAQP (the
default), qpOASES, OSQP or IPOPT). ``formulation='nlp'`` keeps the paper's controls
``rho, phi`` and is solved by IPOPT. Both share the same data and are built once; only
numbers change between solves.

When no verified plan comes out (infeasible, failed, over the time budget), the
controller uses :meth:`TerrainMpc.fallback_plan`: brake and climb at the limits.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from sar_common.parameters import param
from sar_common.presets import UavLimits

from mpc_controller.route_tracking import TerrainEnvelope, TerrainProfile

QP_SOLVERS = ("qpoases", "osqp", "daqp", "ipopt")
NLP_SOLVERS = ("ipopt",)
FORMULATIONS = ("qp", "nlp")

OK_STATUSES = ("optimal", "suboptimal")


@dataclass(frozen=True)
class MpcConfig:
    """The MPC's settings; the fields with ``param`` are the mpc_controller node's parameters
    (its horizon defaults to the UAV preset's, Table 2; the heights come from the node)."""

    horizon_steps: int = field(default=5, metadata=param("MPC horizon steps N", min_value=1, max_value=50))
    step_duration: float = field(default=3.0, metadata=param(
        "MPC step duration T [s]", min_value=0.1, max_value=60.0))
    substeps: int = field(default=6, metadata=param(
        "terrain-constraint sub-points per MPC step", min_value=1, max_value=100))
    goal_height: float = 55.0         # [m] above terrain
    min_height: float = 35.0          # [m] above terrain, hard
    plan_margin: float = field(default=5.0, metadata=param(
        "soft clearance planned above the minimum [m]", min_value=0.0, max_value=100.0))
    terrain_slope: float = field(default=1.0, metadata=param(
        "slope of the terrain envelope [m/m]", min_value=0.05, max_value=100.0))
    weight_height: float = field(default=1.0, metadata=param(
        "objective weight: height goal tracking", min_value=0.0, max_value=1e6))
    weight_speed: float = field(default=1.0, metadata=param(
        "objective weight: speed (toward v_max)", min_value=0.0, max_value=1e6))
    weight_smooth: float = field(default=0.05, metadata=param(
        "objective weight: velocity changes", min_value=0.0, max_value=1e6))
    weight_margin: float = field(default=100.0, metadata=param(
        "objective weight: giving up the margin", min_value=0.0, max_value=1e9))
    height_scale: float = 10.0        # [m] normalises height errors in the objective
    formulation: str = field(default="qp", metadata=param(
        "qp: speeds as decision variables (a QP); nlp: the paper's rho, phi (IPOPT)", choices=FORMULATIONS))
    # daqp: fastest and silent in bench/bench_mpc.py
    solver: str = field(default="daqp", metadata=param(
        "QP solver (daqp, qpoases, osqp, ipopt); nlp needs ipopt", choices=QP_SOLVERS))
    # CPU time of the controller's thread, not wall time: the time the OS gives other
    # processes does not count, so a lockstep simulation on a busy machine flies what it
    # flies on an idle one (a wall-time budget cut the terrain iterations short there).
    solve_time_budget: float = field(default=0.5, metadata=param(
        "CPU-time budget of one MPC solve [s]; over it -> fallback", min_value=1e-3, max_value=60.0))
    terrain_iterations: int = field(default=2, metadata=param(
        "re-solves with the terrain tangents at the new solution", min_value=0, max_value=20))

    def __post_init__(self) -> None:
        checks = [
            (self.horizon_steps >= 1, "horizon_steps must be >= 1"),
            (self.step_duration > 0, "step_duration must be > 0"),
            (self.substeps >= 1, "substeps must be >= 1"),
            (self.min_height >= 0, "min_height must be >= 0"),
            (self.goal_height >= self.min_height, "goal_height must be >= min_height"),
            (self.plan_margin >= 0, "plan_margin must be >= 0"),
            (self.terrain_slope > 0, "terrain_slope must be > 0"),
            (min(self.weight_height, self.weight_speed, self.weight_smooth, self.weight_margin) >= 0,
             "weights must be >= 0"),
            (self.height_scale > 0, "height_scale must be > 0"),
            (self.solve_time_budget > 0, "solve_time_budget must be > 0"),
            (self.terrain_iterations >= 0, "terrain_iterations must be >= 0"),
            (self.formulation in FORMULATIONS, f"formulation must be one of {FORMULATIONS}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"MpcConfig: {message} (got {self})")
        allowed = QP_SOLVERS if self.formulation == "qp" else NLP_SOLVERS
        if self.solver not in allowed:
            raise ValueError(f"MpcConfig: solver {self.solver!r} not available for formulation "
                             f"{self.formulation!r}; use one of {allowed}")
        values = [self.step_duration, self.goal_height, self.min_height, self.plan_margin,
                  self.terrain_slope, self.weight_height, self.weight_speed, self.weight_smooth,
                  self.weight_margin, self.height_scale, self.solve_time_budget]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"MpcConfig: values must be finite (got {self})")


@dataclass(frozen=True)
class MpcState:
    z: float      # map z [m]
    v_h: float    # horizontal speed along the route [m/s] (the one commanded now)
    v_z: float    # vertical speed [m/s] (the one commanded now)


@dataclass(frozen=True)
class MpcPlan:
    t: np.ndarray          # (N+1,) node times from the plan start [s]
    v_h: np.ndarray        # (N+1,) horizontal speed along the route [m/s]
    v_z: np.ndarray        # (N+1,) vertical speed [m/s]
    s: np.ndarray          # (N+1,) distance along the route [m]
    z: np.ndarray          # (N+1,) height (map z) [m]
    t_sub: np.ndarray      # sub-point times [s]
    s_sub: np.ndarray
    z_sub: np.ndarray
    terrain_sub: np.ndarray  # highest terrain over the sub-intervals next to each sub-point [m]
    status: str            # optimal | suboptimal | infeasible | failed | over_budget | unverified | fallback
    solve_time: float      # [s] wall time
    iterations: int        # solver calls
    slack: float = 0.0     # [m] clearance margin given up
    solver_status: str = ""
    min_clearance: float = field(default=math.nan)  # [m] lowest planned height above terrain

    @property
    def success(self) -> bool:
        return self.status in OK_STATUSES

    @property
    def rho(self) -> np.ndarray:
        """Velocity intensity at the nodes [m/s]."""
        return np.hypot(self.v_h, self.v_z)

    @property
    def phi(self) -> np.ndarray:
        """Incline angle at the nodes [rad]."""
        return np.arctan2(self.v_z, self.v_h)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def velocity_at(self, t: float) -> tuple[float, float]:
        """(v_h, v_z) at time ``t`` after the plan start (linear between nodes, held after)."""
        return float(np.interp(t, self.t, self.v_h)), float(np.interp(t, self.t, self.v_z))


def _reports_infeasible(solver_status: str) -> bool:
    """Whether a solver's return status says "infeasible" (DAQP reports exit flag -1)."""
    return "infeas" in solver_status.lower() or solver_status.strip() == "-1"


@contextlib.contextmanager
def _quiet_c_output():
    """Silence C-level stdout/stderr (qpOASES prints its banner and errors whatever its
    printLevel); a no-op where the descriptors cannot be duplicated."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _node_maps(n: int, m: int, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-point times, and the linear maps from node velocities (N+1) to velocity and
    travelled distance at the sub-points (N*M+1 each)."""
    count = n * m + 1
    t_sub = np.arange(count) * (step / m)
    pv = np.zeros((count, n + 1))
    ps = np.zeros((count, n + 1))
    for i in range(count):
        k = min(i // m, n - 1)
        tau = t_sub[i] - k * step
        pv[i, k] += 1.0 - tau / step
        pv[i, k + 1] += tau / step
        for j in range(k):  # whole steps before: trapezoids
            ps[i, j] += 0.5 * step
            ps[i, j + 1] += 0.5 * step
        ps[i, k] += tau - tau * tau / (2.0 * step)
        ps[i, k + 1] += tau * tau / (2.0 * step)
    return t_sub, pv, ps


class TerrainMpc:
    """The MPC, built once for a vehicle and a configuration; :meth:`solve` per control step."""

    def __init__(self, limits: UavLimits, config: MpcConfig | None = None) -> None:
        self.limits = limits
        self.config = config or MpcConfig()
        c = self.config
        n, m, step = c.horizon_steps, c.substeps, c.step_duration
        self.t_nodes = np.arange(n + 1) * step
        self.t_sub, self._pv, self._ps = _node_maps(n, m, step)
        self.n_sub = n * m
        self.n_var = 2 * n + 1  # v_1..v_N, w_1..w_N, slack
        # Longest distance between two sub-points: the terrain is dilated by it.
        self.dilation = limits.horizontal_speed_max * step / m
        # Gradients flyable at full speed: the height reference rises and falls no steeper.
        v_max = max(limits.horizontal_speed_max, 1e-6)
        self._climb_gradient = max(limits.vertical_speed_max, 1e-3) / v_max
        self._descent_gradient = max(-limits.vertical_speed_min, 1e-3) / v_max
        self._build_objective()
        self._build_constraints()
        self._build_solver()
        self.solves = 0
        self.failures = 0

    # --- construction -----------------------------------------------------------------
    def _build_objective(self) -> None:
        c, lim = self.config, self.limits
        n, nv = c.horizon_steps, self.n_var
        iv, iw, isg = slice(0, n), slice(n, 2 * n), 2 * n
        hs = c.height_scale
        r_z = np.zeros((self.n_sub, nv))          # height at sub-points 1..NM
        r_z[:, iw] = self._ps[1:, 1:] / hs
        r_v = np.zeros((n, nv))                   # speed at nodes 1..N
        r_v[:, iv] = np.eye(n) / max(lim.horizontal_speed_max, 1e-6)
        diff = np.eye(n) - np.eye(n, k=-1)        # velocity changes (the first from v_0)
        a_h = max(lim.horizontal_accel_max, 1e-6) * c.step_duration
        a_v = max(lim.vertical_accel_max, 1e-6) * c.step_duration
        r_dv = np.zeros((n, nv)); r_dv[:, iv] = diff / a_h
        r_dw = np.zeros((n, nv)); r_dw[:, iw] = diff / a_v
        r_s = np.zeros((1, nv)); r_s[0, isg] = 1.0 / max(c.plan_margin, 1e-3)
        self._r = {
            "z": (c.weight_height / self.n_sub, r_z),
            "v": (c.weight_speed / n, r_v),
            "dv": (c.weight_smooth / n, r_dv),
            "dw": (c.weight_smooth / n, r_dw),
            "slack": (c.weight_margin, r_s),
        }
        hess = np.zeros((nv, nv))
        for weight, r in self._r.values():
            hess += 2.0 * weight * r.T @ r
        hess += 1e-9 * np.eye(nv)  # strictly convex, whatever the weights
        self._hess = hess
        self._a_h_scale, self._a_v_scale, self._hs = a_h, a_v, hs

    def _build_constraints(self) -> None:
        c, lim = self.config, self.limits
        n, nv, ns = c.horizon_steps, self.n_var, self.n_sub
        iv, iw, isg = slice(0, n), slice(n, 2 * n), 2 * n
        slope = c.terrain_slope
        diff = np.eye(n) - np.eye(n, k=-1)
        acc_v = np.zeros((n, nv)); acc_v[:, iv] = diff
        acc_w = np.zeros((n, nv)); acc_w[:, iw] = diff
        ceil_z = np.zeros((ns, nv)); ceil_z[:, iw] = self._ps[1:, 1:]
        # Envelope tangents with the margin slack: z - c s + slack >= A, z + c s + slack >= B,
        # z + slack >= F (route_tracking.TerrainEnvelope).
        up = np.zeros((ns, nv)); up[:, iw] = self._ps[1:, 1:]; up[:, iv] = -slope * self._ps[1:, 1:]
        up[:, isg] = 1.0
        down = up.copy(); down[:, iv] = slope * self._ps[1:, 1:]
        flat = up.copy(); flat[:, iv] = 0.0
        cap_v = np.zeros((ns, nv)); cap_v[:, iv] = self._pv[1:, 1:]
        rows = [acc_v, acc_w, ceil_z, up, down, flat, cap_v]
        names = ["acc_v", "acc_w", "ceil_z", "up", "down", "flat", "cap_v"]
        # Incline limits other than +-90 deg are linear in (v_h, v_z): v_z <= tan(phi_max) v_h.
        if lim.incline_max < math.pi / 2 - 1e-9:
            r = np.zeros((n, nv)); r[:, iw] = np.eye(n); r[:, iv] = -math.tan(lim.incline_max) * np.eye(n)
            rows.append(r); names.append("incline_max")
        if lim.incline_min > -math.pi / 2 + 1e-9:
            r = np.zeros((n, nv)); r[:, iw] = -np.eye(n); r[:, iv] = math.tan(lim.incline_min) * np.eye(n)
            rows.append(r); names.append("incline_min")
        self._row = {}
        start = 0
        for name, r in zip(names, rows):
            self._row[name] = slice(start, start + r.shape[0])
            start += r.shape[0]
        self._a = np.vstack(rows)
        self.n_con = self._a.shape[0]

    def _build_solver(self) -> None:
        c = self.config
        n, nv = c.horizon_steps, self.n_var
        budget = c.solve_time_budget
        if c.formulation == "qp" and c.solver != "ipopt":
            opts: dict = {"error_on_fail": False}
            if c.solver == "qpoases":
                opts.update({"printLevel": "none", "CPUtime": budget, "nWSR": 2000, "sparse": False})
            elif c.solver == "osqp":
                opts.update({"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6,
                                      "max_iter": 20000, "polishing": False},
                             "warm_start_primal": True})
            self._quiet = _quiet_c_output if c.solver == "qpoases" else contextlib.nullcontext
            with self._quiet():
                self._qp = ca.conic("mpc_qp", c.solver,
                                    {"h": ca.Sparsity.dense(nv, nv), "a": ca.Sparsity.dense(self.n_con, nv)}, opts)
            # H and A never change: converted to casadi once, not at every call (converting the
            # numpy matrices took half of a 0.3 ms DAQP call on the 2-core machine)
            self._hess_dm, self._a_dm = ca.DM(self._hess), ca.DM(self._a)
            self._nlp = None
            return
        # IPOPT: decision y, mapped to x = (v, w, slack); objective 0.5 x'Hx + g'x, g a parameter.
        y = ca.SX.sym("y", nv)
        if c.formulation == "nlp":
            rho, phi = y[0:n], y[n:2 * n]
            x = ca.vertcat(rho * ca.cos(phi), rho * ca.sin(phi), y[2 * n])
        else:
            x = y
        g = ca.SX.sym("g", nv)
        f = 0.5 * ca.mtimes([x.T, ca.DM(self._hess), x]) + ca.dot(g, x)
        cons = ca.mtimes(ca.DM(self._a), x)
        if c.formulation == "nlp":
            cons = ca.vertcat(cons, x[0:2 * n])  # speed bounds become constraints
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_wall_time": budget, "ipopt.max_iter": 200, "ipopt.tol": 1e-7,
                "ipopt.acceptable_tol": 1e-5, "error_on_fail": False}
        self._nlp = ca.nlpsol("mpc_nlp", "ipopt", {"x": y, "p": g, "f": f, "g": cons}, opts)
        self._qp = None

    # --- problem data ---------------------------------------------------------------
    def horizon_reach(self) -> float:
        """Longest distance along the route the horizon can cover [m]."""
        return self.limits.horizontal_speed_max * float(self.t_nodes[-1])

    def profile_extent(self) -> tuple[float, float]:
        """(behind, ahead) [m]: the stretch of route :meth:`solve` needs in its profile."""
        pad = self.dilation + 1.0
        return pad, self.horizon_reach() + pad

    def _guesses(self, v0: float, warm: MpcPlan | None, shift: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Node speeds (N+1) at which to take the first tangents.

        First the ambitious ones, all tried, the best kept: the previous plan (shifted) and
        full acceleration to the maximum speed. If none is feasible, the cautious ones in
        order, the first feasible kept: holding ``v0``, braking to 60 %, 30 % and 0 % of it
        (the last is the least demanding: if it fails, the problem is infeasible).
        """
        lim = self.limits
        ambitious = []
        if warm is not None and warm.success:
            v = np.interp(self.t_nodes + shift, warm.t, warm.v_h)
            v[0] = v0
            ambitious.append(v)
        ambitious.append(np.minimum(v0 + lim.horizontal_accel_max * self.t_nodes, lim.horizontal_speed_max))
        cautious = []
        for fraction in (1.0, 0.6, 0.3, 0.0):
            floor = max(fraction * v0, lim.horizontal_speed_min)
            cautious.append(np.maximum(v0 + lim.horizontal_accel_min * self.t_nodes, floor))
        return ambitious, cautious

    # --- solve ---------------------------------------------------------------------
    def solve(self, state: MpcState, profile: TerrainProfile, ceiling: float = math.inf,
              min_height: float | None = None, goal_height: float | None = None,
              warm: MpcPlan | None = None, warm_shift: float = 0.0) -> MpcPlan:
        """Plan from ``state`` along ``profile`` (distance 0 = the UAV's projection).

        ``warm`` (a previous plan, started ``warm_shift`` seconds ago) gives the first
        guess and warm-starts the solver. Returns a plan whose ``status`` says whether it
        can be flown (``success``); if not, it is :meth:`fallback_plan` (brake and climb).
        """
        started, cpu_started = time.perf_counter(), time.thread_time()
        c, lim = self.config, self.limits
        n = c.horizon_steps
        h_min = c.min_height if min_height is None else float(min_height)
        h_goal = max(c.goal_height if goal_height is None else float(goal_height), h_min)
        if not (math.isfinite(state.z) and math.isfinite(state.v_h) and math.isfinite(state.v_z)):
            raise ValueError(f"MPC state must be finite, got {state}")
        behind, ahead = self.profile_extent()
        if profile.length < ahead - 1e-6 or profile.s[0] > -behind + profile.spacing + 1e-6:
            raise ValueError(f"terrain profile [{profile.s[0]:.0f}, {profile.length:.0f}] m does not cover "
                             f"[-{behind:.0f}, {ahead:.0f}] m")
        v0 = float(np.clip(state.v_h, lim.horizontal_speed_min, lim.horizontal_speed_max))
        w0 = float(np.clip(state.v_z, lim.vertical_speed_min, lim.vertical_speed_max))
        z0 = float(state.z)
        ceiling = math.inf if ceiling is None else float(ceiling)
        self.solves += 1
        envelope = profile.envelope(self.dilation, c.terrain_slope)
        reference = profile.flyable_reference(h_goal, self._climb_gradient, self._descent_gradient)

        ambitious, cautious = self._guesses(v0, warm, warm_shift)
        x0 = self._warm_x(warm, warm_shift, v0, w0)
        best, best_cost = None, math.inf
        status, solver_status, calls = "failed", "", 0
        for group, keep_first in ((ambitious, False), (cautious, True)):
            for v_guess in group:
                calls += 1
                x, st, feasible, cost = self._solve_once(v0, w0, z0, self._ps @ v_guess, envelope, profile,
                                                         reference, h_min, ceiling, x0)
                if feasible and cost < best_cost:
                    best, best_cost, solver_status = x, cost, st
                    if keep_first:
                        break
                elif not feasible and best is None:
                    solver_status = st
                    status = "infeasible" if _reports_infeasible(st) else "failed"
            if best is not None:
                break
        if best is not None:
            status = "optimal" if solver_status == "optimal" else "suboptimal"
            for _ in range(c.terrain_iterations):  # tangents at the new solution
                if time.thread_time() - cpu_started > c.solve_time_budget:
                    break
                s_now = self._ps @ np.concatenate([[v0], best[:n]])
                calls += 1
                x, st, feasible, _ = self._solve_once(v0, w0, z0, s_now, envelope, profile, reference, h_min,
                                                      ceiling, best)
                if not feasible:
                    break  # keep the last feasible iterate (it is still safe)
                moved = float(np.max(np.abs(self._ps @ np.concatenate([[v0], x[:n]]) - s_now)))
                best, solver_status = x, st
                status = "optimal" if st == "optimal" else "suboptimal"
                if moved < profile.spacing:
                    break
        elapsed = time.perf_counter() - started  # reported; the budget counts CPU time
        over_budget = time.thread_time() - cpu_started > c.solve_time_budget
        plan = None
        if best is not None:
            plan = self._make_plan(best, v0, w0, z0, profile, h_min, status, solver_status, calls)
            if plan.min_clearance < h_min - 1e-3:
                plan, status = None, "unverified"  # should not happen: the envelope is conservative
            elif over_budget:
                plan, status = None, "over_budget"
        if plan is None:
            self.failures += 1
            fb = self.fallback_plan(MpcState(z0, v0, w0))
            return replace(fb, status=status, solve_time=elapsed, iterations=calls, solver_status=solver_status)
        return replace(plan, solve_time=elapsed)

    def _make_plan(self, x, v0, w0, z0, profile, h_min, status, solver_status, calls) -> MpcPlan:
        n, m = self.config.horizon_steps, self.config.substeps
        v_nodes = np.concatenate([[v0], x[:n]])
        w_nodes = np.concatenate([[w0], x[n:2 * n]])
        s_sub = self._ps @ v_nodes
        z_sub = z0 + self._ps @ w_nodes
        # Independent check on the raw profile: the highest terrain of each sub-interval
        # below both of its ends (the first sub-interval starts at the measured z_0).
        seg_max = profile.window_max(np.minimum(s_sub[:-1], s_sub[1:]), np.maximum(s_sub[:-1], s_sub[1:]))
        lows = np.minimum(z_sub[:-1], z_sub[1:])
        lows[0] = z_sub[1]
        next_to = seg_max.copy()
        next_to[:-1] = np.maximum(seg_max[:-1], seg_max[1:])
        return MpcPlan(
            t=self.t_nodes.copy(), v_h=v_nodes, v_z=w_nodes, s=s_sub[::m].copy(), z=z_sub[::m].copy(),
            t_sub=self.t_sub.copy(), s_sub=s_sub, z_sub=z_sub, terrain_sub=np.concatenate([[seg_max[0]], next_to]),
            status=status, solve_time=0.0, iterations=calls, slack=max(0.0, float(x[2 * n])),
            solver_status=solver_status, min_clearance=float(np.min(lows - seg_max)),
        )

    def _warm_x(self, warm: MpcPlan | None, shift: float, v0: float, w0: float) -> np.ndarray:
        n = self.config.horizon_steps
        if warm is not None and warm.success:
            v = np.interp(self.t_nodes[1:] + shift, warm.t, warm.v_h)
            w = np.interp(self.t_nodes[1:] + shift, warm.t, warm.v_z)
        else:
            v = np.full(n, v0)
            w = np.full(n, w0)
        return np.concatenate([v, w, [0.0]])

    def _problem_data(self, v0: float, w0: float, z0: float, s_guess: np.ndarray, envelope: TerrainEnvelope,
                      profile: TerrainProfile, reference: np.ndarray, h_min: float, ceiling: float):
        """Linear term g, constraint bounds and variable bounds of the QP for given numbers."""
        c, lim = self.config, self.limits
        n = c.horizon_steps
        big = math.inf
        z_fixed = z0 + self._ps[1:, 0] * w0      # the part of z_sub fixed by z0, w0
        s_fixed = self._ps[1:, 0] * v0           # the part of s_sub fixed by v0
        zref = np.interp(s_guess[1:], profile.s, reference)
        refs = {
            "z": (zref - z_fixed) / self._hs,
            "v": np.ones(n),
            "dv": np.concatenate([[v0 / self._a_h_scale], np.zeros(n - 1)]),
            "dw": np.concatenate([[w0 / self._a_v_scale], np.zeros(n - 1)]),
            "slack": np.zeros(1),
        }
        g = np.zeros(self.n_var)
        for key, (weight, r) in self._r.items():
            g -= 2.0 * weight * r.T @ refs[key]
        a_tan, b_tan, f_tan = envelope.tangents(s_guess[1:])
        slope = c.terrain_slope
        # Curvature speed caps at sub-points, v * kappa <= omega_max, never below what
        # braking from v0 can reach (that would only make the problem infeasible).
        tol = self.dilation
        lo = np.maximum(np.minimum(s_guess[:-1], s_guess[1:]) - tol, 0.0)
        hi = np.maximum(s_guess[:-1], s_guess[1:]) + tol
        kappa = profile.curvature_max(lo, hi)
        cap = np.where(kappa > 1e-9, lim.yaw_rate_max / np.maximum(kappa, 1e-12), big)
        cap = np.maximum(cap, v0 + lim.horizontal_accel_min * self.t_sub[1:] + 1e-6)
        lba = np.full(self.n_con, -big)
        uba = np.full(self.n_con, big)
        step = c.step_duration
        rows = self._row
        lba[rows["acc_v"]] = lim.horizontal_accel_min * step
        uba[rows["acc_v"]] = lim.horizontal_accel_max * step
        lba[rows["acc_v"].start] += v0
        uba[rows["acc_v"].start] += v0
        lba[rows["acc_w"]] = lim.vertical_accel_min * step
        uba[rows["acc_w"]] = lim.vertical_accel_max * step
        lba[rows["acc_w"].start] += w0
        uba[rows["acc_w"].start] += w0
        if math.isfinite(ceiling):
            uba[rows["ceil_z"]] = ceiling - z_fixed
        lba[rows["up"]] = a_tan + h_min + c.plan_margin - (z_fixed - slope * s_fixed)
        lba[rows["down"]] = b_tan + h_min + c.plan_margin - (z_fixed + slope * s_fixed)
        lba[rows["flat"]] = f_tan + h_min + c.plan_margin - z_fixed
        uba[rows["cap_v"]] = cap - self._pv[1:, 0] * v0
        for name in ("incline_max", "incline_min"):  # homogeneous rows: <= 0
            if name in rows:
                uba[rows[name]] = 0.0
        lbx = np.concatenate([np.full(n, lim.horizontal_speed_min), np.full(n, lim.vertical_speed_min), [0.0]])
        ubx = np.concatenate([np.full(n, lim.horizontal_speed_max), np.full(n, lim.vertical_speed_max),
                              [c.plan_margin]])
        return g, lba, uba, lbx, ubx

    def _solve_once(self, v0, w0, z0, s_guess, envelope, profile, reference, h_min, ceiling, x0):
        """One solver call; returns (x, solver status, feasible, objective value)."""
        c = self.config
        n = c.horizon_steps
        g, lba, uba, lbx, ubx = self._problem_data(v0, w0, z0, s_guess, envelope, profile, reference, h_min,
                                                   ceiling)
        x0 = np.clip(x0, lbx, ubx)
        if self._qp is not None:
            with self._quiet():
                sol = self._qp(h=self._hess_dm, g=g, a=self._a_dm, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0)
            stats = self._qp.stats()
            x = np.asarray(sol["x"]).reshape(-1)
        elif c.formulation == "nlp":
            lim = self.limits
            y0 = np.concatenate([np.hypot(x0[:n], x0[n:2 * n]), np.arctan2(x0[n:2 * n], x0[:n]), x0[2 * n:]])
            rho_max = math.hypot(lim.horizontal_speed_max, max(abs(lim.vertical_speed_min), lim.vertical_speed_max))
            lby = np.concatenate([np.zeros(n), np.full(n, lim.incline_min), [0.0]])
            uby = np.concatenate([np.full(n, rho_max), np.full(n, lim.incline_max), [c.plan_margin]])
            sol = self._nlp(x0=y0, p=g, lbx=lby, ubx=uby, lbg=np.concatenate([lba, lbx[:2 * n]]),
                            ubg=np.concatenate([uba, ubx[:2 * n]]))
            stats = self._nlp.stats()
            y = np.asarray(sol["x"]).reshape(-1)
            x = np.concatenate([y[:n] * np.cos(y[n:2 * n]), y[:n] * np.sin(y[n:2 * n]), y[2 * n:]])
        else:
            sol = self._nlp(x0=x0, p=g, lbx=lbx, ubx=ubx, lbg=lba, ubg=uba)
            stats = self._nlp.stats()
            x = np.asarray(sol["x"]).reshape(-1)
        raw = str(stats.get("return_status", ""))
        success = bool(stats.get("success", False))
        # Judge feasibility ourselves, the same way for every solver (metres and m/s).
        if not np.all(np.isfinite(x)):
            return x, raw or "failed", False, math.inf
        ax = self._a @ x
        viol = max(float(np.max(lba - ax, initial=0.0)), float(np.max(ax - uba, initial=0.0)),
                   float(np.max(lbx - x, initial=0.0)), float(np.max(x - ubx, initial=0.0)))
        if viol > 1e-4:
            return x, raw or "failed", False, math.inf
        x = np.clip(x, lbx, ubx)
        cost = float(0.5 * x @ self._hess @ x + g @ x)
        return x, "optimal" if success else (raw or "suboptimal"), True, cost

    # --- fallback --------------------------------------------------------------------
    def fallback_plan(self, state: MpcState) -> MpcPlan:
        """Brake and climb at the limits: speed down to zero, climb rate up to the maximum.

        Setpoints taken from it change no faster than the acceleration limits allow; the
        controller still passes them through the safety guard.
        """
        lim = self.limits
        v0 = float(np.clip(state.v_h, lim.horizontal_speed_min, lim.horizontal_speed_max)) \
            if math.isfinite(state.v_h) else 0.0
        w0 = float(np.clip(state.v_z, lim.vertical_speed_min, lim.vertical_speed_max)) \
            if math.isfinite(state.v_z) else 0.0
        z0 = float(state.z) if math.isfinite(state.z) else math.nan
        # Nodes every 0.5 s so that the linear interpolation follows the acceleration limits.
        t = np.arange(0.0, float(self.t_nodes[-1]) + 1e-9, 0.5)
        v = np.maximum(v0 + lim.horizontal_accel_min * t, min(lim.horizontal_speed_min, v0))
        w = np.minimum(w0 + lim.vertical_accel_max * t, lim.vertical_speed_max)
        v[0], w[0] = v0, w0
        dt = np.diff(t)
        s = np.concatenate([[0.0], np.cumsum(0.5 * dt * (v[1:] + v[:-1]))])
        z = z0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (w[1:] + w[:-1]))])
        return MpcPlan(t=t, v_h=v, v_z=w, s=s, z=z, t_sub=t.copy(), s_sub=s, z_sub=z,
                       terrain_sub=np.full_like(t, math.nan), status="fallback", solve_time=0.0, iterations=0)
