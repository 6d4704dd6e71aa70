"""Scenario GeoJSON: the paper's default (Table 5), the prior m0, the flight-area offset, and
clear refusals of malformed files."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon

from sar_common.geodesy import GeoAnchor
from terrain_server import make_default_scenario
from terrain_server.scenario import (
    ScenarioError,
    default_scenario_path,
    domain_mask,
    load_scenario,
    parse_scenario,
    prior_density,
    working_grid,
    zone_fraction,
)

TABLE5 = {"A": (432_734.0, 25), "B": (470_233.0, 27), "C": (613_709.0, 26)}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(default_scenario_path())


@pytest.fixture(scope="module")
def raw():
    return json.loads(default_scenario_path().read_text())


def test_default_scenario_matches_table5(scenario):
    assert scenario.anchor.latitude == 45.2368 and scenario.anchor.longitude == 14.2031
    assert [z.name for z in scenario.zones] == ["A", "B", "C"]
    for zone in scenario.zones:
        area, people = TABLE5[zone.name]
        # Measured independently: shoelace formula on the ENU vertices.
        x, y = zone.polygon[:, 0], zone.polygon[:, 1]
        shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        assert shoelace == pytest.approx(area, rel=0.005)
        assert zone.area == pytest.approx(shoelace, rel=1e-9)
        assert zone.people == people
        assert 5 <= len(zone.polygon) <= 6  # irregular pentagons
    assert scenario.min_height_above_terrain == 35.0
    assert scenario.max_altitude > scenario.min_height_above_terrain


def test_default_zones_are_close_but_disjoint(scenario):
    polys = {z.name: Polygon(z.polygon) for z in scenario.zones}
    assert sorted(polys) == ["A", "B", "C"]  # Mission 1 searches zones A, B and C (Table 5)
    for a in polys:
        for b in polys:
            if a < b:
                assert polys[a].intersection(polys[b]).area == 0.0
                assert polys[a].distance(polys[b]) < 100.0  # contiguous-ish, paths between them


def test_flight_area_offset_between_50_and_100_m(scenario):
    flight = scenario.flight_area_polygon()
    boundary = flight.exterior
    union = shapely.union_all([Polygon(z.polygon) for z in scenario.zones])
    for zone in scenario.zones:
        poly = Polygon(zone.polygon)
        assert flight.contains(poly.buffer(50.0)), zone.name
        gap = poly.distance(boundary)
        assert 50.0 <= gap <= 100.0, (zone.name, gap)
    # Nowhere is the flight area more than 100 m from the zones.
    assert union.buffer(100.0).contains(flight)
    assert max(Point(p).distance(union) for p in scenario.flight_area) <= 100.0


def test_home_inside_flight_area(scenario):
    flight = scenario.flight_area_polygon()
    assert flight.buffer(1e-6).contains(Point(0.0, 0.0))


def test_prior_sums_to_one_and_follows_people_per_area(scenario):
    grid = working_grid(scenario, 5.0, 150.0)
    m0 = prior_density(scenario, grid)
    assert m0.shape == grid.shape
    assert m0.min() >= 0.0
    assert m0.sum() * grid.cell_area == pytest.approx(1.0, abs=1e-12)
    domain = domain_mask(scenario, grid)
    assert (m0[~domain] == 0).all()
    densities = {}
    for zone in scenario.zones:
        interior = zone_fraction(zone.polygon, grid) == 1.0
        values = m0[interior]
        assert values.size > 1000 and np.ptp(values) < 1e-15  # uniform inside the zone
        densities[zone.name] = values[0]
    for a in "ABC":
        for b in "ABC":
            expected = (TABLE5[a][1] / TABLE5[a][0]) / (TABLE5[b][1] / TABLE5[b][0])
            assert densities[a] / densities[b] == pytest.approx(expected, rel=0.005)
    # Each zone holds its share of the people (up to rasterisation of the edges).
    total = sum(p for _, p in TABLE5.values())
    for zone in scenario.zones:
        mass = (m0 * (zone_fraction(zone.polygon, grid) > 0)).sum() * grid.cell_area
        assert mass == pytest.approx(zone.people / total, rel=0.01)
    outside = np.ones(grid.shape, bool)
    for zone in scenario.zones:
        outside &= zone_fraction(zone.polygon, grid) == 0
    assert (m0[outside] == 0).all()


def test_zone_densities_integrate_to_one(scenario):
    assert sum(z.density * z.area for z in scenario.zones) == pytest.approx(1.0, rel=1e-12)


def test_working_grid_covers_flight_area_with_margin(scenario):
    grid = working_grid(scenario, 5.0, 150.0)
    x_min, x_max, y_min, y_max = grid.extent
    fa = scenario.flight_area
    assert x_min <= fa[:, 0].min() - 150 and x_max >= fa[:, 0].max() + 150
    assert y_min <= fa[:, 1].min() - 150 and y_max >= fa[:, 1].max() + 150
    assert x_max - x_min < np.ptp(fa[:, 0]) + 300 + 10
    with pytest.raises(ScenarioError, match="resolution"):
        working_grid(scenario, 0.0, 10.0)
    with pytest.raises(ScenarioError, match="cells"):
        working_grid(scenario, 0.01, 10.0)


def test_shipped_file_is_what_the_generator_writes(raw):
    assert make_default_scenario.build() == raw


def test_no_fly_zone_and_default_flight_area(raw):
    data = copy.deepcopy(raw)
    data["features"] = [f for f in data["features"] if f["properties"]["role"] != "flight_area"]
    data["properties"]["flight_area_offset"] = 60.0
    zone_b = next(f for f in data["features"] if f["properties"].get("name") == "B")
    anchor = GeoAnchor(45.2368, 14.2031, 1180.0)
    sq = np.array([[250.0, -300.0], [350.0, -300.0], [350.0, -200.0], [250.0, -200.0]])
    lat, lon, _ = anchor.to_geodetic(sq[:, 0], sq[:, 1], np.zeros(4))
    ring = [[a, b] for a, b in zip(lon, lat)]
    data["features"].append({"type": "Feature", "properties": {"role": "no_fly", "name": "mast"},
                             "geometry": {"type": "Polygon", "coordinates": [ring + [ring[0]]]}})
    s = parse_scenario(data)
    assert len(s.no_fly_zones) == 1
    flight = s.flight_area_polygon()
    for zone in s.zones:
        assert Polygon(zone.polygon).distance(flight.exterior) == pytest.approx(60.0, abs=1.0)
    grid = working_grid(s, 5.0, 50.0)
    domain = domain_mask(s, grid)
    x, y = grid.meshgrid()
    in_mast = (x > 250) & (x < 350) & (y > -300) & (y < -200)
    assert not domain[in_mast].any()
    m0 = prior_density(s, grid)
    assert (m0[in_mast] == 0).all() and m0.sum() * grid.cell_area == pytest.approx(1.0, abs=1e-12)
    assert zone_b["properties"]["people"] == 27


def test_with_anchor_reprojects(scenario):
    moved = scenario.with_anchor(GeoAnchor(scenario.anchor.latitude, scenario.anchor.longitude, 0.0))
    # At 1180 m the ENU plane is 1180 / 6.37e6 larger: areas differ by ~3.7e-4.
    ratio = scenario.zone("A").area / moved.zone("A").area
    assert ratio == pytest.approx(1 + 2 * 1180.0 / 6.371e6, rel=5e-5)
    assert moved.total_people == scenario.total_people


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(type="Feature"), "FeatureCollection"),
        (lambda d: d.update(features=[]), "no features"),
        (lambda d: d["properties"].pop("home"), "no home point"),
        (lambda d: d["properties"].update(home=[145.2, 95.0]), "longitude, latitude"),
        (lambda d: d["properties"].update(max_altitude=10.0), "max_altitude"),
        (lambda d: d["properties"].update(min_heigth=3.0), "unknown scenario setting"),
        (lambda d: d["features"][0]["properties"].update(people=-1), "'people' must be positive"),
        (lambda d: d["features"][0]["properties"].update(people=float("nan")), "finite"),
        (lambda d: d["features"][1]["properties"].update(name="A"), "duplicate zone name"),
        (lambda d: d["features"][0]["properties"].update(role="target"), "unknown role"),
        (lambda d: d["features"][0]["geometry"].update(type="LineString"), "expected a Polygon"),
        (lambda d: d["features"][0]["geometry"]["coordinates"].append([[14.2, 45.2]] * 4), "holes"),
        (lambda d: d["features"][0]["geometry"].update(coordinates=[[[14.2, 45.2], [14.21, 45.2], [14.2, 45.2]]]),
         "at least 3"),
        (lambda d: d["properties"].update(home=[14.25, 45.2368]), "outside the flight area"),
        (lambda d: d["features"][3]["geometry"]["coordinates"][0].__setitem__(
            slice(None), [[14.2031, 45.2368], [14.2032, 45.2368], [14.2032, 45.2369], [14.2031, 45.2368]]),
         "not inside the flight area"),
    ],
)
def test_malformed_scenarios_are_refused(raw, mutate, message):
    data = copy.deepcopy(raw)
    mutate(data)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data)


def test_bowtie_polygon_is_refused(raw):
    data = copy.deepcopy(raw)
    ring = data["features"][0]["geometry"]["coordinates"][0]
    ring[1], ring[2] = ring[2], ring[1]
    with pytest.raises(ScenarioError, match="invalid polygon"):
        parse_scenario(data)


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(ScenarioError, match="bad.geojson: not valid JSON"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "none.geojson")


def test_home_feature_overrides_collection_settings(raw):
    data = copy.deepcopy(raw)
    del data["properties"]["home"]
    data["features"].append({"type": "Feature", "properties": {"role": "home", "min_height_above_terrain": 40.0},
                             "geometry": {"type": "Point", "coordinates": [14.2031, 45.2368]}})
    s = parse_scenario(data)
    assert s.min_height_above_terrain == 40.0
    assert s.anchor.latitude == 45.2368
