# Defaults of coverage_node (coverage_tracker). Times in sim seconds unless stated.
coverage_node:
  ros__parameters:
    use_sim_time: false         # no clock read: every output carries its capture's stamp
    uav_ids: ['uav0']
    recall_table: ''            # recall of the detector that produces the detections; '' = config/recall_paper_table1.csv (the paper's
                                # Table 1, image-free simulation); run_mission sets the table its mission implies (README)
    coverage_model: independent_looks  # independent_looks: c += -ln(1-p) per image; paper_eq2: c += p (eq. 2 literally)
    publish_period: 5.0         # coverage field c; m and the status go out after every image
    run_id: ''                  # '' = a new id from the wall clock (never resumes a checkpoint)
    checkpoint_path: ''         # e.g. /tmp/sar_coverage.npz; '' = no checkpoints
    checkpoint_period: 30.0
    occlusion: true             # terrain line-of-sight test
    ray_step: 0.0               # [m] along the ground; 0 = half a grid cell
    clearance: 0.05             # [m] terrain must rise this far above a sight line to block it
    status_heartbeat_period: 1.0  # wall seconds between repeated status messages; 0 = off
