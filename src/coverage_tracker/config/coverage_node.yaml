# Defaults of coverage_node (coverage_tracker). Times in sim seconds unless stated.
coverage_node:
  ros__parameters:
    use_sim_time: true
    uav_ids: ['uav0']
    recall_table: ''            # '' = config/recall_measured_yolov8n.csv (the project's detector); the paper's Table 1 is config/recall_paper_table1.csv
    publish_period: 5.0         # coverage field c; m and the status go out after every image
    run_id: ''                  # '' = a new id from the wall clock (never resumes a checkpoint)
    checkpoint_path: ''         # e.g. /tmp/sar_coverage.npz; '' = no checkpoints
    checkpoint_period: 30.0
    occlusion: true             # terrain line-of-sight test
    ray_step: 0.0               # [m] along the ground; 0 = half a grid cell
    clearance: 0.05             # [m] terrain must rise this far above a sight line to block it
    status_heartbeat_period: 1.0  # wall seconds between repeated status messages; 0 = off
