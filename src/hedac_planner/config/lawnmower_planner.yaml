# Lawnmower baseline planner (hedac_planner.lawnmower_planner_node). Units: SI (m, s).
lawnmower_planner:
  ros__parameters:
    use_sim_time: false             # lockstep: epochs are pose stamps, no clock read (free running plans on node time)
    uav_ids: ["uav0"]
    uav_presets: ["matrice_210_v2"]    # sar_common presets (Table 2), one per UAV id
    camera_presets: ["zenmuse_x5s"]    # sar_common presets (Table 3), one per UAV id (or one for all)
    goal_heights: [55.0]               # survey height above terrain per UAV id (or one for all) [m] (Table 4, flight 1)
    side_overlap: 0.2                  # across-track overlap of adjacent strips
    line_angle: auto                   # auto (each zone's longest axis) or ENU degrees (0 = east, CCW)
    repeat_pattern: true               # fly the pattern back in reverse when done
    geofence_margin: 5.0               # the controllers' safety-guard fence inset [m]: waypoints stay inside it
    fence_clearance: 10.0              # survey lines stay this far inside that inset fence [m] (the guard brakes earlier)
    reach_factor: 2.0                  # a survey point not reached within reach_factor x straight flight time
    reach_slack: 30.0                  #   + reach_slack [s] is skipped with a warning
    planning_period: 1.0               # epoch [s sim time]
    lockstep: true                     # plan on the poses at epoch boundaries (planning_period a multiple of the
                                       #   simulator's pose_period); false: on a timer (wall time, MAVLink bridge)
    route_horizon: 30.0                # route duration at full speed [s]
    route_step: 0.5                    # time between route points [s]
