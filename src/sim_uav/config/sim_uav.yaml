# Defaults of the sim_uav node (ROS params-file format). SI units: s, m, rad.
sim_uav:
  ros__parameters:
    uav_ids: ["uav0"]
    uav_presets: ["matrice_210_v2"]      # sar_common presets (Table 2): one for all or one per UAV
    camera_presets: ["zenmuse_x5s"]      # sar_common presets (Table 3): one for all or one per UAV
    capture_interval: [0.0]              # s between images, one for all or per UAV; <= 0: the camera preset's
    dt: 0.1                              # simulation step [s]
    velocity_time_constant: 0.7          # first-order velocity response [s]
    seed: 0                              # odometry noise generator
    odometry_noise_std: 0.0              # position noise on odom/pose only [m]
    start_offsets: [0.0, 0.0]            # flat (dx, dy) pairs from the home point [m]; others at (i * start_spacing, 0)
    start_spacing: 5.0                   # [m]
    start_height: 0.0                    # above the ground at the start point [m]; 0 = on the ground
    start_yaw: 0.0                       # ENU heading [rad]
    lockstep: true                       # wait for every controller's setpoint each step
    lockstep_timeout: 10.0               # longest wait for a setpoint / coverage acknowledgement [wall s]
    startup_timeout: 30.0                # longest wait for the controllers to be discovered [wall s]
    real_time_factor: 0.0                # at most this many times real time (lockstep or free); 0 = as fast as possible
    max_sim_time: 0.0                    # stop after this simulated time [s]; 0 = unlimited
    wait_for_coverage_ack: true          # wait for /search/status to count each capture
    ground_link_timeout: 0.0             # [wall s] /search/status silence = ground unreachable (onboard role: 3); 0 = off
    ground_link_loss_real_time_factor: 1.0  # sim time pace while the ground is unreachable; 0 = as fast as possible
    ground_link_end_wait: 60.0           # [wall s] at the end, wait for the ground to acknowledge the held captures
    setpoint_decay_time: 1.0             # decay to hover of a setpoint not renewed in time [s]; 0 = hover at once
    publish_tf: true                     # /tf and /tf_static (needs tf2_msgs)
    pose_period: 0.5                     # [s sim] pose and /tf at its multiples, a multiple of dt (0 = every step); odometry every step
    publish_images: false                # render camera/image_raw + camera_info at each capture
    image_downscale: 8.0                 # rendered resolution = preset's / this (same FOV): X5S 5280x2970 -> 660x371
    people_total: 78                     # people in the zones, in proportion to their expected people (Table 5)
    people_operators: 2                  # operators standing at the home point
    people_seed: 0                       # people placement and ground texture
    people_walk_speed: 0.0               # largest walking speed [m/s]; 0 = everyone still
    ground_truth_period: 5.0             # [s sim] between /evaluation/people updates while people walk
    wait_for_image_subscriber: ""        # node name (e.g. yolo_detector) to wait for on the images before step 1
    wait_for_detections: false           # each image only once the UAV's detector answered the last (detector in the loop)
