"""WGS84 geodetic <-> local ENU conversions around a fixed anchor (pymap3d does the maths).

The local frame ``map`` is ENU (REP-103) with its origin at the anchor. Heights are in
the DEM's vertical datum; over a few kilometres the difference between the tangent
plane and the ellipsoid (under 1 m at 3 km) is below the DEM's accuracy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# pymap3d is imported where it converts: most nodes import this module for its helpers and
# never convert, and pymap3d (its datetime/ECI machinery) adds 50-90 ms to each node's start.


@dataclass(frozen=True)
class GeoAnchor:
    latitude: float   # [deg]
    longitude: float  # [deg]
    altitude: float   # [m]

    def __post_init__(self) -> None:
        # floats whatever a caller passes (ints, numpy scalars): a ROS message's float64 field
        # takes an int, and rclpy's serializer then aborts the process
        for name in ("latitude", "longitude", "altitude"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (-90.0 <= self.latitude <= 90.0) or not np.isfinite(self.latitude):
            raise ValueError(f"anchor latitude {self.latitude} out of [-90, 90]")
        if not (-180.0 <= self.longitude <= 180.0) or not np.isfinite(self.longitude):
            raise ValueError(f"anchor longitude {self.longitude} out of [-180, 180]")
        if not np.isfinite(self.altitude):
            raise ValueError("anchor altitude must be finite")

    def to_enu(self, latitude, longitude, altitude=None):
        """Geodetic (deg, deg, m) -> ENU (x east, y north, z up) [m]."""
        lat = np.asarray(latitude, dtype=float)
        lon = np.asarray(longitude, dtype=float)
        alt = np.full_like(lat, self.altitude) if altitude is None else np.asarray(altitude, dtype=float)
        import pymap3d

        return pymap3d.geodetic2enu(lat, lon, alt, self.latitude, self.longitude, self.altitude)

    def to_geodetic(self, x, y, z=None):
        """ENU [m] -> geodetic (lat deg, lon deg, alt m)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        z = np.zeros_like(x) if z is None else np.asarray(z, dtype=float)
        import pymap3d

        return pymap3d.enu2geodetic(x, y, z, self.latitude, self.longitude, self.altitude)


# Home point of all flights in the paper (Ucka, Croatia).
PAPER_HOME = GeoAnchor(latitude=45.2368, longitude=14.2031, altitude=0.0)


def wrap_angle(angle):
    """Wrap radians to [-pi, pi)."""
    if type(angle) is float:
        # The per-step callers (route prediction, tracking) pass Python floats: the same
        # floor-mod arithmetic without numpy's scalar overhead (a tenth of the cost).
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
