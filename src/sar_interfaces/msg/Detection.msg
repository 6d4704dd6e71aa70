# One detected object in one image.
float32 x_min                     # pixel box, image coordinates (x right, y down) [px]
float32 y_min
float32 x_max
float32 y_max
float32 score
int32 class_id
string class_name
bool ground_valid                 # false if the ray through the box centre did not meet the DEM
geometry_msgs/Point ground_position  # ENU [m]
float64 latitude                  # WGS84 [deg]
float64 longitude
float64 altitude                  # ellipsoidal [m]
