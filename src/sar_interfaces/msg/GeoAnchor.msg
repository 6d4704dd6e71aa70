# Geodetic anchor (WGS84) of the local ENU frame "map": the point whose ENU coordinates are (0, 0, 0).
float64 latitude   # degrees, positive north
float64 longitude  # degrees, positive east
float64 altitude   # metres in the DEM vertical datum (above mean sea level); map z = altitude - this
