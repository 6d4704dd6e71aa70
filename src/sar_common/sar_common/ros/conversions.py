"""Fast conversions between numpy grids and sar_interfaces messages.

Assigning numpy arrays to message sequence fields element by element is slow (hundreds
of ms for a few MB); going through ``array.array`` over the array's buffer is about
a thousand times faster, so every node uses these helpers.
"""
from __future__ import annotations

import array
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Point32, Polygon
from sar_interfaces.msg import GeoAnchor as GeoAnchorMsg
from sar_interfaces.msg import RasterField, SearchArea

from sar_common import cdr
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.names import MAP_FRAME

if TYPE_CHECKING:
    from sar_common.safety import SafetyLimits


def float32_sequence(values: np.ndarray) -> array.array:
    """A float32 ``array.array`` view-copy of any numeric array (flattened, C order)."""
    flat = np.ascontiguousarray(values, dtype=np.float32).ravel()
    out = array.array("f")
    out.frombytes(flat.tobytes())
    return out


def float64_sequence(values: np.ndarray) -> array.array:
    flat = np.ascontiguousarray(values, dtype=np.float64).ravel()
    out = array.array("d")
    out.frombytes(flat.tobytes())
    return out


def anchor_to_msg(anchor: GeoAnchor) -> GeoAnchorMsg:
    return GeoAnchorMsg(latitude=anchor.latitude, longitude=anchor.longitude, altitude=anchor.altitude)


def anchor_from_msg(msg: GeoAnchorMsg) -> GeoAnchor:
    return GeoAnchor(msg.latitude, msg.longitude, msg.altitude)


def raster_to_msg(
    grid: GridSpec,
    values: np.ndarray,
    field_name: str,
    units: str,
    anchor: GeoAnchor,
    stamp: Time | None = None,
    revision: int = 0,
    frame_id: str = MAP_FRAME,
) -> RasterField:
    if values.shape != grid.shape:
        raise ValueError(f"{field_name}: array shape {values.shape} != grid shape {grid.shape}")
    msg = RasterField()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.field_name = field_name
    msg.units = units
    msg.revision = int(revision)
    msg.resolution = float(grid.resolution)
    msg.origin = Point(x=float(grid.origin_x), y=float(grid.origin_y), z=0.0)
    msg.width = grid.width
    msg.height = grid.height
    msg.data = float32_sequence(values)
    msg.anchor = anchor_to_msg(anchor)
    return msg


def raster_from_msg(msg: RasterField) -> tuple[GridSpec, np.ndarray]:
    """Grid and a float32 ``(height, width)`` array (a copy, safe to modify)."""
    grid = GridSpec(msg.origin.x, msg.origin.y, msg.resolution, int(msg.width), int(msg.height))
    data = np.frombuffer(msg.data, dtype=np.float32) if len(msg.data) else np.zeros(0, np.float32)
    if data.size != grid.width * grid.height:
        raise ValueError(
            f"RasterField '{msg.field_name}': {data.size} values for a {grid.width} x {grid.height} grid"
        )
    return grid, data.reshape(grid.shape).copy()


def polygon_to_msg(vertices: np.ndarray) -> Polygon:
    """(N, 2) ENU vertices -> geometry_msgs/Polygon (z = 0)."""
    return Polygon(points=[Point32(x=float(x), y=float(y), z=0.0) for x, y in np.asarray(vertices)[:, :2]])


def polygon_from_msg(msg: Polygon) -> np.ndarray:
    return np.array([[p.x, p.y] for p in msg.points], dtype=float).reshape(-1, 2)


def seconds_to_time(seconds: float) -> Time:
    sec, nanosec = cdr.stamp_parts(int(round(seconds * 1e9)))
    return Time(sec=sec, nanosec=nanosec)


def time_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def safety_limits_from_msg(msg: SearchArea, margin: float) -> SafetyLimits:
    """The guard's limits carried by a SearchArea (:func:`sar_common.safety.limits_from_search_area`)."""
    from sar_common.safety import limits_from_search_area  # shapely: only for the nodes that guard

    return limits_from_search_area(polygon_from_msg(msg.flight_area), msg.max_altitude, msg.min_height_above_terrain,
                                   tuple(polygon_from_msg(zone) for zone in msg.no_fly_zones), margin)


def take_raster(msg: RasterField, accept: Callable[[GridSpec, np.ndarray, GeoAnchor], Any], logger: Any,
                what: str) -> GridSpec | None:
    """A node's RasterField callback: the grid, float32 values and anchor of ``msg`` handed to
    ``accept``, and the grid returned; a malformed raster (or one ``accept`` refuses with
    ValueError) is logged as ``what`` and ignored (None)."""
    try:
        grid, values = raster_from_msg(msg)
        accept(grid, values, anchor_from_msg(msg.anchor))
    except ValueError as exc:
        logger.error(f"ignoring malformed {what}: {exc}")
        return None
    return grid


def take_message(data: bytes, type_name: str, logger: Any, what: str) -> Any | None:
    """A raw subscription's callback: the message ``type_name`` decoded from ``data`` by
    :mod:`sar_common.cdr`; bytes that are not one are logged as ``what`` with the reason
    (throttled: a broken publisher repeats) and give None, and the node goes on."""
    try:
        return cdr.decode(data, type_name)
    except cdr.CdrDecodeError as exc:
        logger.error(f"{what}: {exc}", throttle_duration_sec=5.0)
        return None


def take_terrain(msg: RasterField, set_terrain: Callable[[GridSpec, np.ndarray], None], logger: Any) -> GridSpec | None:
    """A node's ``/terrain/elevation`` callback: :func:`take_raster` handing the grid and
    elevation to ``set_terrain``, logged with its size (None when ignored)."""
    grid = take_raster(msg, lambda g, values, _anchor: set_terrain(g, values), logger, "terrain")
    if grid is None:
        return None
    logger.info(f"terrain {grid.width} x {grid.height} cells at {grid.resolution} m (revision {msg.revision})")
    return grid
