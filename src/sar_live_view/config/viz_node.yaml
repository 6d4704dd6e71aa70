# Defaults of the viz_node (sar_live_view/viz_node.py); keep in step with the code.
viz_node:
  ros__parameters:
    uav_ids: ["uav0"]
    rate_hz: 1.0                         # grids and markers per wall second, at most
    fix_period: 0.5                      # simulated s between NavSatFix messages per UAV
    marker_height: 0.0                   # z [m, map] of the area outlines
    trajectory_period: 1.0               # simulated s between trajectory points
