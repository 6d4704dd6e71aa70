# Four UAVs sharing one coverage and one potential: two Matrice 210 v2 with the X5S and two
# Mavic 2 Enterprise Dual (Table 2 and 3 presets). The 4-UAV case of bench/bench_mission.py.
mission:
  name: four_uav
  seed: 1
  planner: hedac
  controller: mpc
  dt: 0.1
  planning_period: 1.0
  end:
    sim_time: 1200.0
    eta_target: 0.95
    endurance: true
  uavs:
    - id: uav0
      preset: matrice_210_v2
      camera: zenmuse_x5s
      goal_height: 55.0
    - id: uav1
      preset: mavic_2_enterprise_dual
      camera: mavic_2_enterprise_dual
      goal_height: 55.0
    - id: uav2
      preset: matrice_210_v2
      camera: zenmuse_x5s
      goal_height: 60.0
    - id: uav3
      preset: mavic_2_enterprise_dual
      camera: mavic_2_enterprise_dual
      goal_height: 60.0
terrain:
  dem_path: ""
  scenario_path: ""
  resolution: 5.0
  seed: 1
nodes: {}
