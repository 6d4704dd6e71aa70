"""Where the simulated people are: a pure, seeded placement (no rclpy).

The default follows the paper's experiment: ``total`` people (78) spread uniformly over
the search zones, each zone getting a share proportional to its expected people
(Table 5: A 25, B 27, C 26; largest-remainder rounding so the counts add up exactly),
plus ``operators`` people standing around the home point (ENU origin). Optionally the
standing people walk slowly back and forth along a straight line (a bounded sine, so
they stay near where they were placed); ``walk_speed`` is the largest speed any of them
reaches.

People are :class:`sim_uav.camera_render.Person` objects, which the renderer draws.
Given the same zones, counts and seed, the placement is identical (each zone draws from
its own generator, so a change in one zone's count moves no one in the others).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim_uav.camera_render import CLOTHING, HAIR, POSES, Person, people_positions

DEFAULT_TOTAL = 78
DEFAULT_OPERATORS = 2
OPERATOR_RADIUS = 2.0                   # [m] operators stand on a circle around home
WALK_PERIOD_RANGE = (300.0, 900.0)      # [s] of one back-and-forth
_BATCH = 256


@dataclass(frozen=True)
class ZoneSpec:
    """One search zone as the sim receives it (sar_interfaces/SearchZone)."""

    name: str
    polygon: np.ndarray   # (N, 2) ENU vertices [m], not closed
    people: float         # expected people (the zone weight)


def zone_counts(weights: Sequence[float], total: int) -> list[int]:
    """Integer counts summing to ``total``, proportional to ``weights`` (largest remainder;
    ties go to the earlier zone)."""
    if total < 0:
        raise ValueError(f"people total must be >= 0, got {total}")
    w = np.asarray(weights, dtype=float).reshape(-1)
    if w.size == 0:
        if total:
            raise ValueError(f"cannot place {total} people: no zones")
        return []
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"zone weights must be finite and >= 0, got {w.tolist()}")
    if w.sum() <= 0:
        if total:
            raise ValueError("every zone has zero expected people: cannot share the people out")
        return [0] * w.size
    exact = total * w / w.sum()
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[: total - int(counts.sum())]] += 1
    return [int(c) for c in counts]


def _uniform_in_polygon(rng: np.random.Generator, polygon: np.ndarray, n: int) -> np.ndarray:
    """``n`` points uniform in the polygon (rejection sampling in its bounding box)."""
    import shapely

    poly = shapely.Polygon(polygon)
    if not poly.is_valid or poly.area <= 0:
        raise ValueError("zone polygon is degenerate or self-intersecting")
    shapely.prepare(poly)
    x0, y0, x1, y1 = poly.bounds
    out = np.zeros((0, 2))
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 10_000:
            raise ValueError("zone polygon too thin to place people in")
        cand = np.column_stack((rng.uniform(x0, x1, _BATCH), rng.uniform(y0, y1, _BATCH)))
        out = np.vstack((out, cand[shapely.contains_xy(poly, cand[:, 0], cand[:, 1])]))
    return out[:n]


def _person(rng: np.random.Generator, x: float, y: float, zone: str, walk_speed: float,
            pose: str | None = None) -> Person:
    pose = pose or POSES[int(rng.choice(len(POSES), p=[0.6, 0.25, 0.15]))]
    period = float(rng.uniform(*WALK_PERIOD_RANGE))
    # Max speed of x0 + A sin(2 pi t / T + phi) is 2 pi A / T: keep it <= walk_speed.
    amplitude = walk_speed * period / (2.0 * math.pi) * float(rng.uniform(0.3, 1.0))
    return Person(
        x=float(x), y=float(y), heading=float(rng.uniform(-math.pi, math.pi)), pose=pose,
        clothing=int(rng.integers(len(CLOTHING))), trousers=int(rng.integers(len(CLOTHING))),
        hair=int(rng.integers(len(HAIR))),
        walk_amplitude=amplitude if (pose == "standing" and walk_speed > 0.0) else 0.0,
        walk_period=period, walk_phase=float(rng.uniform(0.0, 2.0 * math.pi)), zone=zone,
    )


def place_people(zones: Sequence[ZoneSpec], total: int = DEFAULT_TOTAL, operators: int = DEFAULT_OPERATORS,
                 seed: int = 0, walk_speed: float = 0.0,
                 home: tuple[float, float] = (0.0, 0.0)) -> list[Person]:
    """The scenario's people: zone people first (in zone order), then the operators.

    ``walk_speed`` [m/s] is the largest walking speed (0: everyone still); operators
    never walk. Raises ValueError on bad counts, weights or polygons.
    """
    if operators < 0:
        raise ValueError(f"operators must be >= 0, got {operators}")
    if not (math.isfinite(walk_speed) and 0.0 <= walk_speed <= 3.0):
        raise ValueError(f"walk_speed must be in [0, 3] m/s (people walk slowly), got {walk_speed}")
    counts = zone_counts([z.people for z in zones], total)
    people: list[Person] = []
    for index, (zone, n) in enumerate(zip(zones, counts)):
        polygon = np.asarray(zone.polygon, dtype=float).reshape(-1, 2)
        if len(polygon) < 3 or not np.all(np.isfinite(polygon)):
            raise ValueError(f"zone {zone.name!r}: polygon needs >= 3 finite vertices")
        if n == 0:
            continue
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, index])
        try:
            points = _uniform_in_polygon(rng, polygon, n)
        except ValueError as exc:
            raise ValueError(f"zone {zone.name!r}: {exc}") from None
        people.extend(_person(rng, px, py, zone.name, walk_speed) for px, py in points)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 1_000_003])
    for k in range(operators):
        a = 2.0 * math.pi * k / operators
        people.append(_person(rng, home[0] + OPERATOR_RADIUS * math.cos(a), home[1] + OPERATOR_RADIUS * math.sin(a),
                              "home", 0.0, pose="standing"))
    return people


def positions(people: Sequence[Person], t: float = 0.0) -> np.ndarray:
    """(n, 2) ENU ground positions at time ``t`` [s]."""
    return people_positions(list(people), t)


def zone_tally(people: Sequence[Person]) -> dict[str, int]:
    """How many people each zone got, zones in order of first appearance."""
    counts: dict[str, int] = {}
    for p in people:
        counts[p.zone] = counts.get(p.zone, 0) + 1
    return counts


def any_walking(people: Sequence[Person]) -> bool:
    return any(p.walk_amplitude > 0.0 for p in people)
