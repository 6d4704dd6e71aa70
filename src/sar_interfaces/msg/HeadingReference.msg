# The planner's reference heading for one UAV (ENU yaw: 0 = east, counter-clockwise positive).
std_msgs/Header header
string uav_id
float64 heading                   # [rad]
geometry_msgs/Vector3 gradient    # potential gradient at the UAV [1/m]; zero when unavailable
string planner                    # hedac | lawnmower
