# Table 2 of Dumencic et al. (UAV specifications) and Table 3 (camera specifications).
# Units as in the paper: degrees, m/s, m/s^2, seconds. presets.py converts to SI.
uavs:
  matrice_210_v2:
    incline_min_deg: -90
    incline_max_deg: 90
    horizontal_speed_min: 0.0
    horizontal_speed_max: 10.0
    vertical_speed_min: -3.0
    vertical_speed_max: 5.0
    horizontal_accel_min: -3.6
    horizontal_accel_max: 2.0
    vertical_accel_min: -2.0
    vertical_accel_max: 2.8
    yaw_rate_max_deg_s: 120
    mpc_steps: 5
    mpc_step_duration: 3.0
    endurance_s: 1500     # the paper's flights lasted about 23 min (Table 4)
  mavic_2_enterprise_dual:
    incline_min_deg: -90
    incline_max_deg: 90
    horizontal_speed_min: 0.0
    horizontal_speed_max: 8.0
    vertical_speed_min: -2.0
    vertical_speed_max: 3.0
    horizontal_accel_min: -3.6
    horizontal_accel_max: 2.0
    vertical_accel_min: -2.0
    vertical_accel_max: 2.8
    yaw_rate_max_deg_s: 30
    mpc_steps: 5
    mpc_step_duration: 3.0
    endurance_s: 1200
# The paper lists two FOV values per camera (c1, c2) without naming the axes; the larger
# one spans the long image side, which is consistent with each camera's aspect ratio.
cameras:
  zenmuse_x5s:
    horizontal_fov_deg: 64.7
    vertical_fov_deg: 39.2
    image_width: 5280
    image_height: 2970
    capture_interval_s: 2.0
  zenmuse_z30:
    horizontal_fov_deg: 56.9
    vertical_fov_deg: 33.9
    image_width: 1920
    image_height: 1080
    capture_interval_s: 2.0
  mavic_2_enterprise_dual:
    horizontal_fov_deg: 72.5
    vertical_fov_deg: 57.58
    image_width: 4056
    image_height: 3040
    capture_interval_s: 2.0
