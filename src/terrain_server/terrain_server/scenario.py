"""Search scenario: home point, search zones with their people, flight area and no-fly zones.

A scenario is a GeoJSON ``FeatureCollection`` (RFC 7946, WGS84 ``[longitude, latitude]``
positions). Scenario-level settings live in the collection's ``"properties"`` member
(a foreign member, which RFC 7946 section 6.1 allows) and/or in the properties of a
``role: "home"`` Point feature; where both give a key, the home feature wins::

    {
      "type": "FeatureCollection",
      "properties": {
        "name": "ucka_2024",
        "home": [14.2031, 45.2368],        # [lon, lat] of the take-off point = ENU anchor
        "home_altitude_amsl": 1180.0,      # optional: ground AMSL at home for the built-in
                                           #   terrain (a DEM, when given, decides instead)
        "min_height_above_terrain": 35.0,  # [m] (default 35, the paper's no-fly height)
        "max_altitude": 150.0,             # [m] geofence ceiling above the home ground
        "flight_area_offset": 75.0         # [m] only used when there is no flight_area feature
      },
      "features": [
        {"type": "Feature", "properties": {"role": "zone", "name": "A", "people": 25},
         "geometry": {"type": "Polygon", "coordinates": [[[lon, lat], ...]]}},
        {"type": "Feature", "properties": {"role": "flight_area"}, "geometry": {"type": "Polygon", ...}},
        {"type": "Feature", "properties": {"role": "no_fly", "name": "antenna"},
         "geometry": {"type": "Polygon" | "MultiPolygon", ...}},
        {"type": "Feature", "properties": {"role": "home"},
         "geometry": {"type": "Point", "coordinates": [lon, lat]}}
      ]
    }

Roles: ``zone`` (the default when ``role`` is missing; needs a unique ``name`` and a
positive ``people`` weight), at most one ``flight_area`` (when absent: the union of the
zones buffered by ``flight_area_offset``), any number of ``no_fly``, at most one
``home``. Polygons must be simple, without holes (model holes in the flight area as
no-fly zones). Every zone must lie inside the flight area and the home point inside
(or on the edge of) it.

The prior (eq. 3, ``m0``) is the paper's: uniform inside each zone with density
``people / area``, normalised so that it integrates to 1 over the domain. With
``P = sum(people)`` the density of zone ``i`` is ``people_i / (P * area_i)``; overlapping
zones add up (the prior is the mixture of the zones' uniform distributions). All
geometry is projected once to the ENU plane of the anchor; areas are measured there.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon as ShapelyPolygon

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec

DEFAULT_SCENARIO_FILE = "default_scenario.geojson"
DEFAULT_MIN_HEIGHT_ABOVE_TERRAIN = 35.0  # [m], the paper's no-fly height
DEFAULT_MAX_ALTITUDE = 150.0             # [m] above the home ground
DEFAULT_FLIGHT_AREA_OFFSET = 75.0        # [m], the paper's 50 to 100 m
MAX_EXTENT = 50_000.0                    # [m] beyond this the flat ENU plane is too crude
MAX_GRID_CELLS = 25_000_000

_ROLES = ("zone", "flight_area", "no_fly", "home")
_SETTINGS = ("name", "description", "home", "home_altitude_amsl", "min_height_above_terrain", "max_altitude",
             "flight_area_offset")


class ScenarioError(ValueError):
    """A scenario file or value the terrain server cannot use; the message says why."""


@dataclass(frozen=True, eq=False)
class Zone:
    """One search zone in the ENU plane of the scenario's anchor."""

    name: str
    polygon: np.ndarray   # (N, 2) ENU vertices [m], not closed
    people: float         # expected people (the zone weight)
    area: float           # [m^2] in the ENU plane
    density: float        # prior density inside the zone [1/m^2]
    lonlat: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))  # (N, 2) [deg]


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything the search needs besides the terrain; ENU geometry in metres."""

    anchor: GeoAnchor
    zones: tuple[Zone, ...]
    flight_area: np.ndarray                 # (N, 2) ENU
    no_fly_zones: tuple[np.ndarray, ...]    # each (N, 2) ENU
    min_height_above_terrain: float         # [m]
    max_altitude: float                     # [m] above anchor.altitude
    name: str = "scenario"
    source: str = ""
    home_altitude_amsl: float | None = None  # ground AMSL at home declared by the file
    flight_area_lonlat: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    no_fly_lonlat: tuple[np.ndarray, ...] = field(repr=False, default=())

    @property
    def total_people(self) -> float:
        return float(sum(z.people for z in self.zones))

    def zone(self, name: str) -> Zone:
        for z in self.zones:
            if z.name == name:
                return z
        raise KeyError(f"no zone named {name!r}; zones: {', '.join(z.name for z in self.zones)}")

    def flight_area_polygon(self) -> ShapelyPolygon:
        return ShapelyPolygon(self.flight_area)

    def with_anchor(self, anchor: GeoAnchor) -> "Scenario":
        """The same scenario re-projected to another anchor (e.g. the DEM's home altitude)."""
        if not self.flight_area_lonlat.size:
            raise ScenarioError("scenario has no geodetic geometry to re-project")
        zones = tuple(
            _make_zone(z.name, _project(anchor, z.lonlat), z.people, self.total_people, z.lonlat)
            for z in self.zones
        )
        return replace(
            self,
            anchor=anchor,
            zones=zones,
            flight_area=_project(anchor, self.flight_area_lonlat),
            no_fly_zones=tuple(_project(anchor, p) for p in self.no_fly_lonlat),
        )


# --------------------------------------------------------------------------- loading


def default_scenario_path() -> Path:
    """The paper's scenario shipped with the package (source tree first, then the install)."""
    candidates = [Path(__file__).resolve().parent.parent / "config" / DEFAULT_SCENARIO_FILE]
    try:  # installed without --symlink-install: share/terrain_server/config
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("terrain_server")) / "config" / DEFAULT_SCENARIO_FILE)
    except Exception:  # noqa: BLE001 - ament index absent or package not installed
        pass
    for path in candidates:
        if path.is_file():
            return path
    raise ScenarioError(f"default scenario not found; looked at: {', '.join(map(str, candidates))}")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario GeoJSON file (see the module docstring for the format)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file {path} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid JSON: {exc}") from exc
    try:
        return parse_scenario(data, source=str(path))
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def parse_scenario(data: Any, source: str = "") -> Scenario:
    """Build a :class:`Scenario` from decoded GeoJSON."""
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise ScenarioError("expected a GeoJSON FeatureCollection")
    features = data.get("features")
    if not isinstance(features, list) or not features:
        raise ScenarioError("the FeatureCollection has no features")
    settings = dict(data.get("properties") or {})
    if not isinstance(settings, dict):
        raise ScenarioError("the collection's 'properties' must be an object")

    zones_geo: list[tuple[str, np.ndarray, float]] = []
    flight_geo: np.ndarray | None = None
    no_fly_geo: list[np.ndarray] = []
    home_lonlat: tuple[float, float] | None = None
    for index, feature in enumerate(features):
        where = f"feature {index}"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise ScenarioError(f"{where}: not a GeoJSON Feature")
        props = feature.get("properties") or {}
        if not isinstance(props, dict):
            raise ScenarioError(f"{where}: 'properties' must be an object")
        role = props.get("role", "zone")
        if role not in _ROLES:
            raise ScenarioError(f"{where}: unknown role {role!r}; expected one of {', '.join(_ROLES)}")
        geometry = feature.get("geometry")
        if role == "home":
            if home_lonlat is not None:
                raise ScenarioError(f"{where}: a second 'home' feature")
            home_lonlat = _point(geometry, where)
            settings.update({k: v for k, v in props.items() if k not in ("role", "name")})
        elif role == "zone":
            name = props.get("name")
            if not isinstance(name, str) or not name.strip():
                raise ScenarioError(f"{where}: a zone needs a non-empty 'name'")
            where = f"zone {name!r}"
            if any(name == z[0] for z in zones_geo):
                raise ScenarioError(f"{where}: duplicate zone name")
            people = _positive(props.get("people"), f"{where}: 'people'")
            zones_geo.append((name, _single_polygon(geometry, where), people))
        elif role == "flight_area":
            if flight_geo is not None:
                raise ScenarioError(f"{where}: a second 'flight_area' feature")
            flight_geo = _single_polygon(geometry, "flight_area")
        else:
            label = f"no_fly {props.get('name', index)!r}"
            no_fly_geo.extend(_polygons(geometry, label))
    if not zones_geo:
        raise ScenarioError("no zone features (role 'zone' with 'name' and 'people')")

    unknown = sorted(set(settings) - set(_SETTINGS))
    if unknown:
        raise ScenarioError(f"unknown scenario setting(s) {', '.join(unknown)}; known: {', '.join(_SETTINGS)}")
    if home_lonlat is None:
        home = settings.get("home")
        if home is None:
            raise ScenarioError("no home point: give collection properties 'home': [lon, lat] or a 'home' Point feature")
        home_lonlat = _position(home, "'home'")
    home_alt = settings.get("home_altitude_amsl")
    home_alt = None if home_alt is None else _finite(home_alt, "'home_altitude_amsl'")
    anchor = GeoAnchor(latitude=home_lonlat[1], longitude=home_lonlat[0], altitude=home_alt or 0.0)
    min_height = _positive(settings.get("min_height_above_terrain", DEFAULT_MIN_HEIGHT_ABOVE_TERRAIN),
                           "'min_height_above_terrain'")
    max_alt = _finite(settings.get("max_altitude", DEFAULT_MAX_ALTITUDE), "'max_altitude'")
    if max_alt <= min_height:
        raise ScenarioError(f"'max_altitude' ({max_alt} m) must exceed 'min_height_above_terrain' ({min_height} m)")

    total_people = sum(p for _, _, p in zones_geo)
    zones = tuple(_make_zone(n, _project(anchor, g, n), p, total_people, g) for n, g, p in zones_geo)
    if flight_geo is None:
        offset = _positive(settings.get("flight_area_offset", DEFAULT_FLIGHT_AREA_OFFSET), "'flight_area_offset'")
        flight_geo = _buffered_union_lonlat(anchor, zones, offset)
    flight = _project(anchor, flight_geo, "flight_area")
    no_fly = tuple(_project(anchor, g, "no_fly zone") for g in no_fly_geo)
    scenario = Scenario(
        anchor=anchor,
        zones=zones,
        flight_area=flight,
        no_fly_zones=no_fly,
        min_height_above_terrain=min_height,
        max_altitude=max_alt,
        name=str(settings.get("name", Path(source).stem if source else "scenario")),
        source=source,
        home_altitude_amsl=home_alt,
        flight_area_lonlat=flight_geo,
        no_fly_lonlat=tuple(no_fly_geo),
    )
    _check_geometry(scenario)
    return scenario


# --------------------------------------------------------------------------- rasters


def working_grid(scenario: Scenario, resolution: float, margin: float) -> GridSpec:
    """The ENU grid covering the flight area and the home point plus ``margin`` on every side."""
    if not (math.isfinite(resolution) and resolution > 0):
        raise ScenarioError(f"resolution must be positive and finite, got {resolution}")
    if not (math.isfinite(margin) and margin >= 0):
        raise ScenarioError(f"margin must be non-negative and finite, got {margin}")
    pts = np.vstack([scenario.flight_area, [[0.0, 0.0]]])
    x_min, y_min = pts.min(axis=0) - margin
    x_max, y_max = pts.max(axis=0) + margin
    cells = math.ceil((x_max - x_min) / resolution) * math.ceil((y_max - y_min) / resolution)
    if cells > MAX_GRID_CELLS:
        raise ScenarioError(
            f"a {x_max - x_min:.0f} m x {y_max - y_min:.0f} m grid at {resolution} m has {cells} cells "
            f"(limit {MAX_GRID_CELLS}); use a coarser resolution"
        )
    return GridSpec.covering(float(x_min), float(x_max), float(y_min), float(y_max), float(resolution))


def domain_mask(scenario: Scenario, grid: GridSpec) -> np.ndarray:
    """Cells whose centre is inside the flight area and outside every no-fly zone."""
    x, y = grid.meshgrid()
    inside = shapely.contains_xy(_prepared(scenario.flight_area), x, y)
    for poly in scenario.no_fly_zones:
        inside &= ~shapely.contains_xy(_prepared(poly), x, y)
    return inside


def zone_fraction(polygon: np.ndarray, grid: GridSpec, supersample: int = 4) -> np.ndarray:
    """Fraction of each cell covered by a polygon, from ``supersample**2`` points per cell."""
    poly = _prepared(polygon)
    out = np.zeros(grid.shape)
    x_min, y_min = polygon.min(axis=0)
    x_max, y_max = polygon.max(axis=0)
    res = grid.resolution
    # Only the cells of the polygon's bounding box are tested.
    c0 = max(int(math.floor((x_min - grid.origin_x) / res)), 0)
    c1 = min(int(math.ceil((x_max - grid.origin_x) / res)), grid.width)
    r0 = max(int(math.floor((y_min - grid.origin_y) / res)), 0)
    r1 = min(int(math.ceil((y_max - grid.origin_y) / res)), grid.height)
    if c1 <= c0 or r1 <= r0:
        return out
    offsets = (np.arange(supersample) + 0.5) / supersample
    xs = grid.origin_x + (np.arange(c0, c1)[:, None] + offsets[None, :]).ravel() * res
    ys = grid.origin_y + (np.arange(r0, r1)[:, None] + offsets[None, :]).ravel() * res
    sx, sy = np.meshgrid(xs, ys)
    hits = shapely.contains_xy(poly, sx, sy).astype(float)
    hits = hits.reshape(r1 - r0, supersample, c1 - c0, supersample).mean(axis=(1, 3))
    out[r0:r1, c0:c1] = hits
    return out


def prior_density(scenario: Scenario, grid: GridSpec) -> np.ndarray:
    """The prior ``m0`` [1/m^2] on the grid: zone densities, 0 elsewhere, ``sum * cell_area == 1``.

    Cells cut by a zone edge get the density times their covered fraction; cells outside
    the domain (flight area minus no-fly zones) get 0, and the rest is renormalised so
    that the probability over the domain is exactly 1 (ratios between zones are kept).
    """
    m0 = np.zeros(grid.shape)
    for zone in scenario.zones:
        m0 += zone.density * zone_fraction(zone.polygon, grid)
    m0[~domain_mask(scenario, grid)] = 0.0
    total = m0.sum() * grid.cell_area
    if not total > 0:
        raise ScenarioError("no zone covers any domain cell of the working grid")
    return m0 / total


# --------------------------------------------------------------------------- helpers


def _make_zone(name: str, polygon: np.ndarray, people: float, total_people: float, lonlat: np.ndarray) -> Zone:
    area = float(ShapelyPolygon(polygon).area)
    return Zone(name=name, polygon=polygon, people=float(people), area=area,
                density=float(people) / (total_people * area), lonlat=lonlat)


def _project(anchor: GeoAnchor, lonlat: np.ndarray, what: str = "polygon") -> np.ndarray:
    east, north, _ = anchor.to_enu(lonlat[:, 1], lonlat[:, 0])
    enu = np.column_stack([east, north]).astype(float)
    far = float(np.max(np.hypot(enu[:, 0], enu[:, 1])))
    if far > MAX_EXTENT:
        raise ScenarioError(f"{what} reaches {far / 1000:.1f} km from the home point (limit {MAX_EXTENT / 1000:.0f} km)")
    return enu


def _buffered_union_lonlat(anchor: GeoAnchor, zones: tuple[Zone, ...], offset: float) -> np.ndarray:
    union = shapely.union_all([ShapelyPolygon(z.polygon) for z in zones]).buffer(offset, quad_segs=8)
    if union.geom_type != "Polygon":
        raise ScenarioError(
            f"zones buffered by {offset} m do not form one flight area; give a 'flight_area' feature"
        )
    ring = np.asarray(union.exterior.coords)[:-1]
    lat, lon, _ = anchor.to_geodetic(ring[:, 0], ring[:, 1], np.zeros(len(ring)))
    return np.column_stack([lon, lat])


def _prepared(polygon: np.ndarray) -> ShapelyPolygon:
    geom = ShapelyPolygon(polygon)
    shapely.prepare(geom)
    return geom


def _check_geometry(scenario: Scenario) -> None:
    flight = scenario.flight_area_polygon()
    _valid(flight, "flight_area")
    tolerance = 0.5  # [m] for rounding of lon/lat in files
    grown = flight.buffer(tolerance)
    for zone in scenario.zones:
        poly = ShapelyPolygon(zone.polygon)
        _valid(poly, f"zone {zone.name!r}")
        if not grown.contains(poly):
            outside = poly.difference(flight).area
            raise ScenarioError(f"zone {zone.name!r} is not inside the flight area ({outside:.0f} m^2 outside)")
    for index, nf in enumerate(scenario.no_fly_zones):
        _valid(ShapelyPolygon(nf), f"no_fly zone {index}")
    home = shapely.Point(0.0, 0.0)
    if flight.distance(home) > 1.0:
        raise ScenarioError(
            f"the home point is {flight.distance(home):.0f} m outside the flight area; take-off must be inside it"
        )


def _valid(poly: ShapelyPolygon, what: str) -> None:
    if not poly.is_valid:
        raise ScenarioError(f"{what}: invalid polygon ({shapely.is_valid_reason(poly)})")
    if not poly.area > 0:
        raise ScenarioError(f"{what}: polygon has no area")


def _finite(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _positive(value: Any, what: str) -> float:
    value = _finite(value, what)
    if value <= 0:
        raise ScenarioError(f"{what} must be positive, got {value}")
    return value


def _position(value: Any, what: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        raise ScenarioError(f"{what}: a position is [longitude, latitude], got {value!r}")
    lon = _finite(value[0], f"{what} longitude")
    lat = _finite(value[1], f"{what} latitude")
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise ScenarioError(f"{what}: [{lon}, {lat}] is not [longitude, latitude] in degrees")
    return lon, lat


def _point(geometry: Any, where: str) -> tuple[float, float]:
    if not isinstance(geometry, dict) or geometry.get("type") != "Point":
        raise ScenarioError(f"{where}: the home feature needs a Point geometry")
    return _position(geometry.get("coordinates"), where)


def _ring(coords: Any, where: str) -> np.ndarray:
    if not isinstance(coords, list) or not coords:
        raise ScenarioError(f"{where}: polygon needs a list of rings")
    if len(coords) > 1:
        raise ScenarioError(f"{where}: polygons with holes are not supported (use no_fly polygons for holes)")
    ring = np.array([_position(p, where) for p in coords[0]], dtype=float) if isinstance(coords[0], list) else None
    if ring is None or len(ring) < 3:
        raise ScenarioError(f"{where}: a polygon ring needs at least 3 positions")
    if np.allclose(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(np.unique(ring, axis=0)) < 3:
        raise ScenarioError(f"{where}: a polygon needs at least 3 distinct vertices")
    return ring


def _single_polygon(geometry: Any, where: str) -> np.ndarray:
    if not isinstance(geometry, dict) or geometry.get("type") != "Polygon":
        kind = geometry.get("type") if isinstance(geometry, dict) else type(geometry).__name__
        raise ScenarioError(f"{where}: expected a Polygon geometry, got {kind}")
    return _ring(geometry.get("coordinates"), where)


def _polygons(geometry: Any, where: str) -> list[np.ndarray]:
    if isinstance(geometry, dict) and geometry.get("type") == "MultiPolygon":
        parts = geometry.get("coordinates")
        if not isinstance(parts, list) or not parts:
            raise ScenarioError(f"{where}: empty MultiPolygon")
        return [_ring(p, where) for p in parts]
    return [_single_polygon(geometry, where)]
