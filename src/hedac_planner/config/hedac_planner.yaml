# HEDAC planner (hedac_planner.hedac_planner_node). Units: SI (m, s).
hedac_planner:
  ros__parameters:
    use_sim_time: false             # lockstep: epochs are pose stamps, no clock read (free running plans on node time)
    uav_ids: ["uav0"]
    uav_presets: ["matrice_210_v2"]   # sar_common presets (Table 2), one per UAV id
    # eq. (5): alpha laplace(u) = beta u - m. Diffusion length L = sqrt(alpha / beta) = 100 m
    # (about 1.5 X5S footprints at 55 m; bench/bench_hedac.py --tune); beta only scales u.
    alpha: 10000.0                     # [m^2]
    beta: 1.0
    planning_resolution: 10.0          # planning grid cell [m]; m is resampled onto it
    solver_method: auto                # auto | dct (rectangle) | splu | pcg
    planning_period: 1.0               # epoch [s sim time]
    lockstep: true                     # plan on the poses at epoch boundaries (planning_period a multiple of the
                                       #   simulator's pose_period); false: on a timer (wall time, MAVLink bridge)
    route_horizon: 30.0                # route duration at full speed [s]
    route_step: 0.5                    # time between route points [s] (spacing v_max * route_step)
