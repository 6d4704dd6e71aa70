# Per-UAV figures of the search.
string uav_id
uint32 images                  # images taken into account by the coverage model
float64 eta_contribution       # probability mass this UAV's images removed (sums over UAVs to eta)
float64 distance_flown         # horizontal distance [m]
float64 height_above_terrain   # at the last image [m]
float64 gsd                    # ground sampling distance at nadir of the last image [cm/px]
float64 footprint_area         # visible ground area of the last image [m^2]
builtin_interfaces/Time last_image_stamp
