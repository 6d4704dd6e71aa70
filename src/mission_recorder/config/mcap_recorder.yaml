# Defaults of the mcap_recorder node (mission_recorder/recorder_node.py); keep in step with the code.
mcap_recorder:
  ros__parameters:
    output: ""                           # MCAP file; empty: mission_<UTC time>.mcap in the working directory
    overwrite: false                     # replace an existing output file
    topics_include: [".*"]               # regexes, full match; [""] also means every topic
    topics_exclude: ["/parameter_events"]
    flush_period: 1.0                    # wall s between flushes (a crash loses at most about this much)
    discovery_period: 0.5                # wall s between topic discovery polls
    chunk_size: 1048576                  # bytes (uncompressed) per MCAP chunk
    compression: "zstd"                  # zstd | lz4 | none
    qos_depth: 2000                      # keep-last depth of each recording subscription (lag it absorbs)
    log_time_from: "node_clock"          # node_clock (system, or simulated under use_sim_time) | recorded_clock
                                         #   (simulated: the latest recorded /clock, no second /clock subscription)
    pre_clock_buffer_mb: 64.0            # held until the first simulated time
    metadata: ""                         # JSON {record: {key: string}} written as MCAP metadata at the start
