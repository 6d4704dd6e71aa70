# Fixed-height, constant-speed controller (mpc_controller.simple_controller_node), one per
# UAV, run in the UAV's namespace (-r __ns:=/uav0). Units: SI (m, s, m/s).
/**/simple_controller:
  ros__parameters:
    use_sim_time: false             # no clock read: every setpoint carries its odometry's stamp
    uav_id: uav0
    uav_preset: matrice_210_v2        # sar_common presets (Table 2)
    goal_height: 55.0                 # flight height above terrain [m]; the minimum (35 m) and the
                                      # geofence come only from /search/area (the scenario)
    planning_period: 1.0              # must match the planner's [s sim time]
    lockstep: true                    # false: answer every odometry at once with the latest route (wall time, MAVLink bridge)
    cruise_speed: -1.0                # [m/s]; < 0 = the vehicle's maximum
    height_gain: 0.5                  # [1/s] climb rate per metre of height error
    terrain_lookahead_time: 10.0      # [s] of route scanned ahead for rises
    clearance_margin: 5.0             # [m] over the minimum when clearing a rise ahead
    lookahead_distance: 20.0
    lookahead_time: 2.0
    yaw_gain: 1.0
    corridor_half_width: 10.0
    velocity_reset: 4.0
    response_time: 0.7
    ceiling_margin: 2.0
    tube_height: 3.0                  # (used by the MPC only)
    tube_speed: 2.5
    route_change_tolerance: 5.0
    guard_horizon: 0.5
    geofence_margin: 5.0
    sim_step: 0.1
    status_every_n_steps: 10          # controller/status every N steps (and on every mode change)
    # link loss (mpc_controller.link_loss; the onboard role sets the timeout): no route covering
    # the epoch for link_loss_timeout wall s -> fly the last route, then hold, then (option) home
    link_loss_timeout: 0.0            # [wall s]; 0 = off (one host: the planner is always reachable)
    link_keep_route_time: 10.0        # [s] flying the last route after the loss
    link_hold_time: 30.0              # [s] then holding position
    link_return_home: false           # then fly home (the first position seen); false: hold until the link is back
    link_home_radius: 15.0            # [m] home reached: hold there
    link_catch_up_time: 10.0          # [wall s] after the link is back, for the planner to catch up
