"""Topic, service and frame names: the one place every package takes them from.

Global topics are absolute. Per-UAV topics are relative names that live under the
UAV's namespace (``/uav0``, ``/uav1``, ...); use :func:`uav_topic` to build them.
Frames follow REP-105: ``map`` is the local ENU frame anchored at the geodetic home
point, ``odom`` coincides with ``map`` in simulation, and each UAV has
``<uav>/base_link`` and ``<uav>/camera_optical``.
"""

# --- frames (REP-105) -------------------------------------------------------
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_LINK = "base_link"
CAMERA_OPTICAL_FRAME = "camera_optical"

# --- global topics ----------------------------------------------------------
CLOCK = "/clock"
TERRAIN_ELEVATION = "/terrain/elevation"        # sar_interfaces/RasterField, transient local
SEARCH_AREA = "/search/area"                    # sar_interfaces/SearchArea, transient local
PRIOR_DENSITY = "/search/prior"                 # sar_interfaces/RasterField, transient local
COVERAGE = "/search/coverage"                   # sar_interfaces/RasterField
UNDETECTED_DENSITY = "/search/undetected"       # sar_interfaces/RasterField (m)
SEARCH_STATUS = "/search/status"                # sar_interfaces/SearchStatus
POTENTIAL = "/planner/potential"                # sar_interfaces/RasterField (u)
PEOPLE_GROUND_TRUTH = "/evaluation/people"      # geometry_msgs/PoseArray, evaluation only
MISSION_EVENTS = "/mission/events"              # std_msgs/String
# standard visualisation topics (sar_live_view.viz_node), for Foxglove and RViz without extensions
TERRAIN_GRID = "/terrain/elevation_grid"        # nav_msgs/OccupancyGrid, transient local (0..100 = min..max)
UNDETECTED_GRID = "/search/undetected_grid"     # nav_msgs/OccupancyGrid of m (100 = the prior's maximum)
POTENTIAL_GRID = "/planner/potential_grid"      # nav_msgs/OccupancyGrid of u (100 = the field's maximum)
COVERAGE_GRID = "/search/coverage_grid"         # nav_msgs/OccupancyGrid of 1 - exp(-c) (100 = certain)
AREA_MARKERS = "/search/area_markers"           # visualization_msgs/MarkerArray, transient local
ROUTE_MARKERS = "/planner/route_markers"        # visualization_msgs/MarkerArray (every UAV's route)
DETECTION_MARKERS = "/search/detection_markers"  # visualization_msgs/MarkerArray (ground positions)
LIVE_VIEW_STATUS = "/live_view/status"          # diagnostic_msgs/DiagnosticStatus (clients, drops)
TF = "/tf"                                      # tf2_msgs/TFMessage (map -> <uav>/base_link)
TF_STATIC = "/tf_static"                        # tf2_msgs/TFMessage, latched (base_link -> camera frames)

# --- services ----------------------------------------------------------------
GET_HEIGHT = "/terrain/get_height"              # sar_interfaces/GetHeight

# --- per-UAV topics (relative: resolved inside the UAV namespace) -----------
ODOMETRY = "odom"                               # nav_msgs/Odometry
POSE = "pose"                                   # geometry_msgs/PoseStamped
CAMERA_CAPTURE = "camera/capture"               # sar_interfaces/CameraCapture
CAMERA_IMAGE = "camera/image_raw"               # sensor_msgs/Image
CAMERA_INFO = "camera/camera_info"              # sensor_msgs/CameraInfo
DETECTIONS = "detections"                       # sar_interfaces/DetectionArray
DETECTIONS_IMAGE = "detections/image"           # sensor_msgs/Image (annotated debug)
REFERENCE_HEADING = "planner/heading"           # sar_interfaces/HeadingReference
REFERENCE_ROUTE = "planner/route"               # nav_msgs/Path
SETPOINT = "setpoint/velocity"                  # geometry_msgs/TwistStamped, ENU, frame map
CONTROLLER_STATUS = "controller/status"         # diagnostic_msgs/DiagnosticStatus
GNSS_FIX = "fix"                                # sensor_msgs/NavSatFix from the odometry (viz_node)
# mavlink_bridge (a real aircraft's autopilot)
GPS_FIX = "gps/fix"                             # sensor_msgs/NavSatFix of the autopilot (AMSL altitude)
BATTERY = "battery"                             # sensor_msgs/BatteryState
MAVLINK_STATUS = "mavlink/status"               # diagnostic_msgs/DiagnosticStatus (link, mode, counters)
SRV_MAVLINK_ARM = "mavlink/arm"                 # std_srvs/SetBool
SRV_MAVLINK_TAKEOFF = "mavlink/takeoff"         # std_srvs/Trigger
SRV_MAVLINK_LAND = "mavlink/land"               # std_srvs/Trigger
SRV_MAVLINK_HOLD = "mavlink/hold"               # std_srvs/Trigger
SRV_MAVLINK_RETURN = "mavlink/return"           # std_srvs/Trigger
SRV_MAVLINK_ENGAGE = "mavlink/engage"           # std_srvs/Trigger


def uav_namespace(uav_id: str) -> str:
    """Absolute namespace of one UAV, e.g. ``uav0`` -> ``/uav0``."""
    if not uav_id or not uav_id.replace("_", "").isalnum() or uav_id[0].isdigit():
        raise ValueError(f"invalid UAV id {uav_id!r}: use letters, digits and '_', not starting with a digit")
    return "/" + uav_id


def uav_topic(uav_id: str, relative: str) -> str:
    """Absolute name of a per-UAV topic, e.g. ``uav_topic('uav0', ODOMETRY)`` -> ``/uav0/odom``."""
    return f"{uav_namespace(uav_id)}/{relative}"


def uav_frame(uav_id: str, frame: str) -> str:
    """Frame id of a UAV-attached frame, e.g. ``uav0/base_link``."""
    uav_namespace(uav_id)
    return f"{uav_id}/{frame}"
