# One image capture event: the camera pose and intrinsics at the instant of exposure.
std_msgs/Header header           # stamp: exposure time; frame_id: ENU frame of camera_pose ("map")
string uav_id
uint32 sequence                  # per-camera image counter, starting at 1
geometry_msgs/Pose camera_pose   # optical frame pose in the ENU frame (z forward = viewing direction)
string camera_model              # preset name, e.g. zenmuse_x5s
float64 horizontal_fov           # full horizontal field of view [rad] (along image width)
float64 vertical_fov             # full vertical field of view [rad] (along image height)
uint32 image_width               # [px]
uint32 image_height              # [px]
