# Terrain-aware MPC controller (mpc_controller.mpc_controller_node), one per UAV, run in
# the UAV's namespace (-r __ns:=/uav0). Units: SI (m, s, m/s); weights are unitless.
/**/mpc_controller:
  ros__parameters:
    use_sim_time: false             # no clock read: every setpoint carries its odometry's stamp
    uav_id: uav0
    uav_preset: matrice_210_v2        # sar_common presets (Table 2)
    goal_height: 55.0                 # flight height goal above terrain [m] (Table 4); the minimum (35 m)
                                      # and the geofence come only from /search/area (the scenario)
    planning_period: 1.0              # must match the planner's [s sim time]
    lockstep: true                    # false: answer every odometry at once with the latest route (wall time, MAVLink bridge)
    # MPC (paper section 3.2, Table 2: N = 5 steps of 3 s)
    horizon_steps: 5
    step_duration: 3.0                # [s]
    substeps: 6                       # terrain-constraint sub-points per step (every 0.5 s)
    formulation: qp                   # qp (v_h, v_z decision variables) | nlp (rho, phi; IPOPT)
    solver: daqp                      # daqp | qpoases | osqp | ipopt (see bench/bench_mpc.py)
    solve_time_budget: 0.5            # [s] CPU time per solve (not wall: lockstep runs stay reproducible on a busy machine); over it -> brake-and-climb fallback (p95 is ~1-10 ms)
    # MPC re-solve period [s sim time]; 0 = every sim step (10 Hz). A re-solve is also due at
    # once on a guard intervention, a route that leaves the old one by more than
    # route_change_tolerance, or the vehicle leaving the tube below. The choice of 1 s and its
    # measurements (eta, violations, fallbacks; default and steep terrain): README.md.
    replan_period: 1.0
    tube_height: 3.0                  # [m] measured height off the plan's -> re-solve
    tube_speed: 2.5                   # [m/s] measured horizontal speed off the plan's -> re-solve
    route_change_tolerance: 5.0       # [m] a new route this close to the old one keeps the plan (0: never)
    terrain_iterations: 2             # re-solves with terrain tangents at the new solution
    plan_margin: 5.0                  # soft clearance planned above the minimum [m]
    terrain_slope: 1.0                # slope of the terrain envelope [m/m]
    weight_height: 1.0
    weight_speed: 1.0
    weight_smooth: 0.05
    weight_margin: 100.0
    # route following
    lookahead_distance: 20.0          # cross-track law lookahead, at least [m]
    lookahead_time: 2.0               # ... and this many seconds at the current speed
    yaw_gain: 1.0                     # [1/s]
    corridor_half_width: 10.0         # terrain checked this far either side of the route [m]
    velocity_reset: 4.0               # [m/s] commanded-vs-measured gap that restarts from the measurement
    response_time: 0.7                # [s] vehicle velocity lag the MPC start accounts for (sim_uav's tau)
    ceiling_margin: 2.0               # [m] planned distance below the search area's max_altitude
    # safety guard (sar_common.safety)
    guard_horizon: 0.5                # [s] the setpoint is held this long, then braking, in its prediction
    geofence_margin: 5.0              # [m] inset of the flight-area polygon
    sim_step: 0.1                     # [s] used until two odometry stamps give the step
    status_every_n_steps: 10          # controller/status every N steps (and on every mode change)
    # link loss (mpc_controller.link_loss; the onboard role sets the timeout): no route covering
    # the epoch for link_loss_timeout wall s -> fly the last route, then hold, then (option) home
    link_loss_timeout: 0.0            # [wall s]; 0 = off (one host: the planner is always reachable)
    link_keep_route_time: 10.0        # [s] flying the last route after the loss
    link_hold_time: 30.0              # [s] then holding position
    link_return_home: false           # then fly home (the first position seen); false: hold until the link is back
    link_home_radius: 15.0            # [m] home reached: hold there
    link_catch_up_time: 10.0          # [wall s] after the link is back, for the planner to catch up
