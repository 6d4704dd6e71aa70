# State of the search as a whole.
std_msgs/Header header      # stamp: simulation / mission time the status is valid for
float64 eta                 # probability that the target has been found, eq. (4)
float64 elapsed             # mission time since the first image [s]
uint32 images_total
string run_id               # identifies the mission run this bookkeeping belongs to
bool valid                  # false if the bookkeeping lost state (e.g. restart without a checkpoint)
UavSearchStatus[] uavs
