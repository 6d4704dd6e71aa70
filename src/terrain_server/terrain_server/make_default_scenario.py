"""Generate ``config/default_scenario.geojson``: the paper's Ucka search (Table 5).

Three zones A, B, C lie on the ridge south of the home point (45.2368 N, 14.2031 E, the
operators' station on the highest point): A on the western flank, B on the eastern one,
C further down the ridge, separated by paths a few tens of metres wide. Their outlines are
irregular pentagons drawn in the ENU plane and scaled about their centroids so that the
ENU areas match Table 5 (A 432 734, B 470 233, C 613 709 m^2); the flight area is their
union buffered by 75 m (the paper's 50 to 100 m offset). Run it to rewrite the file::

    python -m terrain_server.make_default_scenario [output.geojson]
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import shapely
from shapely.affinity import scale
from shapely.geometry import Polygon

from sar_common.geodesy import GeoAnchor

HOME = GeoAnchor(latitude=45.2368, longitude=14.2031, altitude=1180.0)
FLIGHT_AREA_OFFSET = 75.0  # [m]
DECIMALS = 8               # 1e-8 deg ~ 1 mm

# name -> (Table 5 area [m^2], people, rough ENU outline [m] around the home point)
ZONES: dict[str, tuple[float, float, list[tuple[float, float]]]] = {
    "A": (432_734.0, 25, [(-30, -45), (-640, -95), (-790, -600), (-360, -775), (-40, -680)]),
    "B": (470_233.0, 27, [(30, -45), (610, 5), (790, -520), (430, -765), (45, -690)]),
    "C": (613_709.0, 26, [(-395, -830), (450, -810), (640, -1350), (-40, -1530), (-490, -1230)]),
}


def _exact_area(outline: list[tuple[float, float]], area: float) -> Polygon:
    poly = Polygon(outline)
    factor = float(np.sqrt(area / poly.area))
    return scale(poly, xfact=factor, yfact=factor, origin="centroid")


def _lonlat(ring: np.ndarray) -> list[list[float]]:
    lat, lon, _ = HOME.to_geodetic(ring[:, 0], ring[:, 1], np.zeros(len(ring)))
    coords = [[round(float(a), DECIMALS), round(float(b), DECIMALS)] for a, b in zip(lon, lat)]
    return coords + [coords[0]]  # GeoJSON rings are closed


def build() -> dict:
    """The default scenario as a GeoJSON dictionary."""
    polygons = {name: _exact_area(outline, area) for name, (area, _, outline) in ZONES.items()}
    flight = shapely.union_all(list(polygons.values())).buffer(FLIGHT_AREA_OFFSET, quad_segs=8)
    flight = flight.simplify(0.5)  # drops near-collinear buffer vertices, moves the edge < 0.5 m
    features = []
    for name, (area, people, _) in ZONES.items():
        ring = np.asarray(polygons[name].exterior.coords)[:-1]
        features.append({
            "type": "Feature",
            "properties": {"role": "zone", "name": name, "people": people, "table5_area_m2": area},
            "geometry": {"type": "Polygon", "coordinates": [_lonlat(ring)]},
        })
    features.append({
        "type": "Feature",
        "properties": {"role": "flight_area", "offset_m": FLIGHT_AREA_OFFSET},
        "geometry": {"type": "Polygon", "coordinates": [_lonlat(np.asarray(flight.exterior.coords)[:-1])]},
    })
    return {
        "type": "FeatureCollection",
        "properties": {
            "name": "ucka_2024_paper",
            "description": "Ucka (Croatia) search of 27.10.2024: zones A, B, C of Table 5, home point of all flights.",
            "home": [HOME.longitude, HOME.latitude],
            "home_altitude_amsl": HOME.altitude,
            "min_height_above_terrain": 35.0,
            "max_altitude": 150.0,
        },
        "features": features,
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent / "config" / "default_scenario.geojson"
    out.write_text(json.dumps(build(), indent=1) + "\n", encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
