# Defaults of the live_view node (sar_live_view/live_view_node.py); keep in step with the code.
live_view:
  ros__parameters:
    host: "0.0.0.0"                      # every interface, as foxglove_bridge
    port: 8765                           # foxglove_bridge's port; 0 = any free port
    topics_include: [".*"]
    topics_exclude: ["/parameter_events"]
    client_queue: 200                    # messages per client before the oldest is dropped (counted)
    sdk_backlog: 64                      # the SDK's own per-client outbox
    qos_depth: 10
    discovery_period: 0.5                # wall s
    status_period: 1.0                   # wall s between /live_view/status messages
    latched_cache: 1                     # last samples of a latched topic given to late clients
