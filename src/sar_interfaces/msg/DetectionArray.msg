# Detections of one image.
std_msgs/Header header            # stamp: exposure time of the image
string uav_id
uint32 image_sequence
geometry_msgs/Pose camera_pose    # ENU pose of the camera optical frame at capture
float32 gsd                       # nadir ground sampling distance [cm/px]
uint32 image_width
uint32 image_height
Detection[] detections
