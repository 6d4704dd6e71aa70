"""Records every topic of a run to a ROS 2 MCAP file (raw CDR, ros2msg schemas, zstd chunks, periodic flush) and recovers files left by a crashed recording."""
