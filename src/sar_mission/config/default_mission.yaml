# The built-in default scenario: the paper's Mission 1 / Flight 1 setup (Table 4) on the
# built-in karst terrain: one Matrice 210 v2 with a Zenmuse X5S, goal height 55 m (the
# scenario's minimum height above terrain, 35 m, holds for every node),
# zones A, B and C (Table 5), HEDAC + MPC.
mission:
  name: default
  seed: 1
  planner: hedac            # hedac | lawnmower
  controller: mpc           # mpc | simple
  dt: 0.1                   # sim step [s] = setpoint period (10 Hz)
  planning_period: 1.0      # planner epoch [s]
  end:
    sim_time: 1500.0        # [s]; the paper's flight 1 lasted about 23 min
    eta_target: 0.95        # stop early once eta reaches this
    endurance: true         # stop when a UAV reaches its preset's endurance
  camera:                   # simulated camera images and the YOLO detector in the loop
    images: false           # sim_uav renders camera/image_raw at each capture
    downscale: 8            # rendered resolution = camera's / downscale (X5S: 660 x 371, GSD x 8: 10.6 cm/px at 55 m)
    detector: false         # one yolo_detector per UAV (implies images); report adds figure14.png
                            # recall table: Table 1 without the detector, the model's measured table with it
  uavs:
    - id: uav0
      preset: matrice_210_v2
      camera: zenmuse_x5s
      goal_height: 55.0
terrain:
  dem_path: ""              # "" = built-in karst terrain
  scenario_path: ""         # "" = default zones A, B, C (Table 5)
  resolution: 5.0           # [m]
  seed: 1
# Per-node parameter overrides, merged over each package's config/<node>.yaml.
nodes: {}
