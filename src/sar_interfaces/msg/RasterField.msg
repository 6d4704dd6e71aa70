# A georeferenced scalar field on a regular ENU grid (REP-103: x east, y north, metres).
# Cell (row, col) covers x in [origin.x + col*resolution, origin.x + (col+1)*resolution)
# and y in [origin.y + row*resolution, origin.y + (row+1)*resolution); row 0 is the southern edge.
std_msgs/Header header     # frame_id is the ENU frame (normally "map"); stamp: time the field is valid for
string field_name          # elevation | prior | coverage | undetected | potential | ...
string units               # e.g. "m", "1/m^2", "1"
uint64 revision            # increases whenever the data changes (lets consumers detect stale copies)
float64 resolution         # cell edge length [m]
geometry_msgs/Point origin # ENU coordinates of the south-west corner of cell (0, 0); z unused
uint32 width               # number of columns (along x / east)
uint32 height              # number of rows (along y / north)
float32[] data             # row-major, len = width * height; NaN marks cells outside the domain or without data
GeoAnchor anchor           # geodetic anchor of the ENU frame
