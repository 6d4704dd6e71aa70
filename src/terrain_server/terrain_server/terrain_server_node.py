"""Terrain server node: publishes the terrain, the prior and the search area (latched), and
answers height queries.

Topics (``sar_common.names``, QoS ``LATCHED``):
- ``TERRAIN_ELEVATION``: RasterField ``elevation`` [m], map-frame z on the working grid;
- ``PRIOR_DENSITY``: RasterField ``prior`` [1/m^2], the zones' densities, 0 elsewhere in the
  domain and NaN outside it (flight area minus no-fly zones); sums to 1 / cell_area;
- ``SEARCH_AREA``: SearchArea (anchor, flight area, no-fly zones, zones, altitude limits).
Service ``GET_HEIGHT`` (GetHeight): bilinear terrain z at any points; ``valid`` is false
and the value NaN outside the grid or for non-finite input.

If the DEM or the scenario cannot be used the node logs why and exits with status 1.
"""
from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sar_interfaces.msg import RasterField, SearchArea, SearchZone
from sar_interfaces.srv import GetHeight

from sar_common import names
from sar_common.ros.conversions import anchor_to_msg, float64_sequence, polygon_to_msg, raster_to_msg
from sar_common.ros.node_main import run_node
from sar_common.ros.params import declare_dataclass
from sar_common.ros.qos import LATCHED
from terrain_server.node_config import TerrainServerConfig
from terrain_server.terrain import build_search_world

NODE_NAME = "terrain_server"


class TerrainServer(Node):
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((TerrainServerConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        c: TerrainServerConfig = declare_dataclass(self, TerrainServerConfig)
        world = build_search_world(c.scenario_path, c.dem_path, c.resolution, c.seed, margin=c.margin,
                                   relief=c.builtin_relief, max_missing_fraction=c.max_missing_fraction)
        self.terrain, self.scenario, domain = world.terrain, world.scenario, world.domain
        grid = self.terrain.grid

        stamp = self.get_clock().now().to_msg()
        self._elevation_pub = self.create_publisher(RasterField, names.TERRAIN_ELEVATION, LATCHED)
        self._prior_pub = self.create_publisher(RasterField, names.PRIOR_DENSITY, LATCHED)
        self._area_pub = self.create_publisher(SearchArea, names.SEARCH_AREA, LATCHED)
        self._elevation_pub.publish(
            raster_to_msg(grid, self.terrain.elevation, "elevation", "m", self.terrain.anchor, stamp, revision=1))
        self._prior_pub.publish(
            raster_to_msg(grid, world.prior, "prior", "1/m^2", self.terrain.anchor, stamp, revision=1))
        self._area_pub.publish(self._search_area_msg(stamp))
        self._service = self.create_service(GetHeight, names.GET_HEIGHT, self._on_get_height)
        self._log_summary(domain)

    def _search_area_msg(self, stamp) -> SearchArea:
        s = self.scenario
        msg = SearchArea()
        msg.header.stamp = stamp
        msg.header.frame_id = names.MAP_FRAME
        msg.anchor = anchor_to_msg(self.terrain.anchor)
        msg.flight_area = polygon_to_msg(s.flight_area)
        msg.no_fly_zones = [polygon_to_msg(p) for p in s.no_fly_zones]
        msg.zones = [
            SearchZone(name=z.name, polygon=polygon_to_msg(z.polygon), area=z.area, people=z.people, density=z.density)
            for z in s.zones
        ]
        msg.max_altitude = float(s.max_altitude)
        msg.min_height_above_terrain = float(s.min_height_above_terrain)
        return msg

    def _on_get_height(self, request: GetHeight.Request, response: GetHeight.Response) -> GetHeight.Response:
        try:
            x = np.asarray(request.x, dtype=float)
            y = np.asarray(request.y, dtype=float)
            if x.shape != y.shape:
                response.message = f"x has {x.size} values but y has {y.size}: nothing computed"
                return response
            z = self.terrain.height_at(x, y)
            valid = np.isfinite(z)
            response.elevation = float64_sequence(z)
            response.valid = valid.tolist()
            bad = int(x.size - valid.sum())
            if bad:
                x0, x1, y0, y1 = self.terrain.grid.extent
                response.message = (f"{bad} of {x.size} points invalid (non-finite or outside the terrain grid "
                                    f"x [{x0:.0f}, {x1:.0f}] m, y [{y0:.0f}, {y1:.0f}] m)")
            else:
                response.message = "ok"
        except Exception as exc:  # noqa: BLE001 - a bad request must never take the server down
            self.get_logger().warning(f"get_height failed: {exc}")
            response.elevation = []
            response.valid = []
            response.message = f"error: {exc}"
        return response

    def _log_summary(self, domain: np.ndarray) -> None:
        t, s, grid = self.terrain, self.scenario, self.terrain.grid
        x0, x1, y0, y1 = grid.extent
        log = self.get_logger()
        log.info(f"terrain: {t.source}")
        log.info(
            f"grid: {grid.width} x {grid.height} cells at {grid.resolution:g} m "
            f"({(x1 - x0) / 1000:.2f} km x {(y1 - y0) / 1000:.2f} km, x [{x0:.0f}, {x1:.0f}], y [{y0:.0f}, {y1:.0f}])"
        )
        log.info(
            f"anchor {t.anchor.latitude:.6f} N {t.anchor.longitude:.6f} E, home ground {t.anchor.altitude:.1f} m AMSL; "
            f"elevation {t.elevation.min():.1f} to {t.elevation.max():.1f} m (relief {t.relief():.0f} m on the grid, "
            f"{t.relief(domain):.0f} m in the domain)"
        )
        log.info(
            f"scenario '{s.name}': flight area {s.flight_area_polygon().area / 1e6:.3f} km^2, "
            f"{len(s.no_fly_zones)} no-fly zone(s), min height above terrain {s.min_height_above_terrain:g} m, "
            f"ceiling {s.max_altitude:g} m above home"
        )
        for z in s.zones:
            log.info(f"zone {z.name}: area {z.area:,.0f} m^2, people {z.people:g}, density {z.density:.4e} 1/m^2")
        top = float(t.elevation[domain].max()) if domain.any() else 0.0
        if top + s.min_height_above_terrain > s.max_altitude:
            log.warning(
                f"the ceiling ({s.max_altitude:g} m) is below the highest ground of the domain ({top:.0f} m) plus the "
                f"minimum height above terrain ({s.min_height_above_terrain:g} m): part of the area cannot be flown"
            )
        log.info(f"publishing {names.TERRAIN_ELEVATION}, {names.PRIOR_DENSITY}, {names.SEARCH_AREA}; "
                 f"serving {names.GET_HEIGHT}")


def main(args: list[str] | None = None) -> int:
    return run_node(TerrainServer, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
