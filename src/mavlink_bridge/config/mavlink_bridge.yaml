# Defaults of the mavlink_bridge node (ROS params-file format). SI units: s, m, rad, Hz.
# One node per UAV: run each with its own uav_id and connection_url.
mavlink_bridge:
  ros__parameters:
    uav_id: "uav0"
    connection_url: "udpin:0.0.0.0:14540"   # PX4 SITL/companion port; serial: "serial:/dev/ttyACM0:921600"
    baud: 921600                           # serial URLs without a baud rate
    dialect: "auto"                        # auto (from HEARTBEAT.autopilot) | px4 | ardupilot
    source_system: 1                       # companion computer on the vehicle's system id
    source_component: 191                  # MAV_COMP_ID_ONBOARD_COMPUTER
    heartbeat_type: "onboard"              # onboard | gcs (ArduPilot FS_GCS counts heartbeats of SYSID_MYGCS)
    target_system: 0                       # 0: the first autopilot heard
    target_component: 1
    heartbeat_period: 1.0
    heartbeat_timeout: 3.0                 # autopilot lost after this silence
    command_timeout: 1.0                   # COMMAND_ACK wait per attempt
    command_retries: 3
    setpoint_rate: 20.0                    # PX4 stream rate (>= 10 Hz)
    setpoint_timeout: 0.5                  # stop streaming this long after the last ROS setpoint
    offboard_warmup: 1.0                   # stream this long before requesting OFFBOARD (PX4)
    ardupilot_refresh: 1.0                 # re-send GUIDED targets at least this often (< 3 s GUID_TIMEOUT)
    engage_timeout: 10.0
    recovery_policy: "hold"                # after an autopilot link loss: hold | return | resume
    telemetry_rate: 20.0                   # requested GLOBAL_POSITION_INT / ATTITUDE rate
    request_streams: true
    offboard_attempts: 5                   # OFFBOARD requests before giving up (status ERROR, no re-arm)
    offboard_backoff: 0.5                  # wait after the first refusal [s], doubling ...
    offboard_backoff_max: 4.0              # ... up to this (all within engage_timeout)
    position_timeout: 1.0                  # position older than this, heartbeat fine: stale
    home_request_period: 2.0               # re-request HOME_POSITION until it arrives
    timesync_period: 1.0                   # TIMESYNC requests (0: none; the autopilot's are answered)
    gcs_url: ""                            # forward the autopilot to a GCS, e.g. "udpout:127.0.0.1:14550"
    autopilot_fence: true                  # upload flight area + ceiling as the autopilot's geofence
    max_failsafe_delay: 5.0                # pre-arm: COM_OF_LOSS_T / GUID_TIMEOUT must not exceed this
    signing_key_file: ""                   # MAVLink 2 signing key (32 bytes or 64 hex digits); "" = off
    uav_preset: "matrice_210_v2"           # Table 2 limits for the guard
    geofence_margin: 5.0                   # flight area shrunk by this much
    guard_horizon: 1.0                     # guard look-ahead [s]: telemetry age + command latency + response
    require_limits: true                   # no setpoint forwarded before search area and terrain
    auto_engage: true                      # arm, take off, enter OFFBOARD on the first setpoints
    auto_takeoff: true
    takeoff_height: 20.0                   # above home [m]
    takeoff_timeout: 60.0
    orientation: "yaw"                     # base_link heading-only (as sim_uav) | full attitude
    publish_tf: true
    publish_rate: 20.0                     # max odom/pose rate (0: every GLOBAL_POSITION_INT)
    status_period: 0.5
    camera_preset: "zenmuse_x5s"           # Table 3 camera: FOV and image size of camera/capture
    captures_in_flight_only: true          # no camera/capture for images taken on the ground
