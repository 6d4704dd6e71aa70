# Geometry of the search: the flight area (the geofence in the horizontal plane), the zones
# carrying the prior, and no-fly zones inside the flight area.
std_msgs/Header header
GeoAnchor anchor
geometry_msgs/Polygon flight_area     # ENU [m]
geometry_msgs/Polygon[] no_fly_zones  # ENU [m]
SearchZone[] zones
float64 max_altitude                  # geofence ceiling, metres above the anchor altitude
float64 min_height_above_terrain      # [m]
