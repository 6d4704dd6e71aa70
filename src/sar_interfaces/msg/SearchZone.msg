# One search zone: a polygon in the ENU frame with its share of the target prior.
string name
geometry_msgs/Polygon polygon  # ENU vertices [m], not closed (last vertex != first)
float64 area                   # [m^2], measured in the ENU plane
float64 people                 # expected number of people (the zone weight)
float64 density                # prior probability density inside the zone [1/m^2]
