"""HEDAC against the lawnmower baseline over N seeds: time to eta = 0.5 and 0.8, their ratio.

    python bench/compare_planners.py [--seeds 10] [--duration 4500] [--jobs 2] [--out runs/compare_planners]
    python bench/compare_planners.py --quick          # 2 seeds x 300 s: about a minute
    python bench/compare_planners.py --graph ...      # over DDS (run_mission) instead of the core loop

Both planners fly the same mission (the default scenario's UAV, camera, sensing model and
MPC + guard) on the same terrain and prior per seed:

- seed k: the built-in karst terrain of seed k, and the zones of Table 5 moved by seed k
  (each zone shifted up to ``--zone-shift`` metres and turned up to 30 degrees about its
  centroid; the flight area is the zones and the home point, buffered 75 m as the default
  scenario's). Seed 1 is the default scenario itself (zones as in the paper).
- the mission ends at ``--duration`` simulated seconds (the UAVs' endurance is ignored:
  this is a study of the planners, not of the battery) or once eta reaches 0.8.

By default the missions fly in the in-process core loop (``sar_mission.core_loop``: the
nodes' pure modules in lockstep, the same eta as the DDS graph at every capture, tested for
both planners); ``--graph`` flies every mission over DDS through ``run_mission`` instead.
Prints per planner the time to eta 0.5 and 0.8 (mean and 95 % Student-t interval over the
seeds that reach it; the others' eta at the end), the lawnmower / HEDAC ratio of those
times per seed, the distance flown and the limit violations; writes ``eta_compare.png``
(mean eta(t) and the min-max band over seeds) and ``results.json`` to ``--out``.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PLANNERS = ("hedac", "lawnmower")
LEVELS = (0.5, 0.8)
FLIGHT_AREA_OFFSET = 75.0  # [m] as the default scenario's flight area around its zones
HEIGHT_TOLERANCE = 0.35    # [m] the report's: max(1 % of 35 m, 0.1 m)


# --- the scenario of a seed --------------------------------------------------------------
def moved_scenario(seed: int, shift: float, out: Path) -> Path:
    """The default scenario with its zones moved by ``seed`` (seed 1: unmoved), as GeoJSON."""
    import shapely
    import shapely.ops
    from shapely import affinity
    from shapely.geometry import LineString, Point, Polygon

    from sar_common.geodesy import GeoAnchor
    from terrain_server.scenario import default_scenario_path

    data = json.loads(default_scenario_path().read_text())
    if seed == 1:
        path = out / "scenario_seed1.geojson"
        path.write_text(json.dumps(data))
        return path
    lon0, lat0 = data["properties"]["home"]
    anchor = GeoAnchor(latitude=lat0, longitude=lon0, altitude=0.0)
    rng = np.random.default_rng(seed)
    moved = []
    features = []
    for feature in data["features"]:
        role = feature["properties"].get("role", "zone")
        if role == "flight_area":
            continue
        if role == "zone":
            lonlat = np.asarray(feature["geometry"]["coordinates"][0], float)
            x, y, _ = anchor.to_enu(lonlat[:, 1], lonlat[:, 0])
            poly = Polygon(np.column_stack([x, y]))
            radius, direction = shift * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
            poly = affinity.rotate(poly, rng.uniform(-30.0, 30.0), origin="centroid")
            poly = affinity.translate(poly, radius * math.cos(direction), radius * math.sin(direction))
            moved.append(poly)
            feature = copy.deepcopy(feature)
            feature["geometry"]["coordinates"] = [_lonlat(anchor, np.asarray(poly.exterior.coords))]
        features.append(feature)
    zones = shapely.union_all(moved)
    home = Point(0.0, 0.0)
    to_home = LineString([home, shapely.ops.nearest_points(zones, home)[0]])
    area = shapely.union_all([zones, to_home.buffer(1.0)]).buffer(FLIGHT_AREA_OFFSET).simplify(5.0)
    if area.geom_type != "Polygon":
        area = area.convex_hull
    area = Polygon(area.exterior)  # no holes: a scenario models holes as no-fly zones
    features.append({"type": "Feature", "properties": {"role": "flight_area", "offset_m": FLIGHT_AREA_OFFSET},
                     "geometry": {"type": "Polygon",
                                  "coordinates": [_lonlat(anchor, np.asarray(area.exterior.coords))]}})
    data = dict(data, features=features)
    data["properties"] = dict(data["properties"], name=f"{data['properties']['name']}_seed{seed}")
    path = out / f"scenario_seed{seed}.geojson"
    path.write_text(json.dumps(data))
    return path


def _lonlat(anchor, xy: np.ndarray) -> list[list[float]]:
    lat, lon, _ = anchor.to_geodetic(xy[:, 0], xy[:, 1])
    return [[float(a), float(b)] for a, b in zip(lon, lat)]


# --- one mission -------------------------------------------------------------------------
@dataclass
class Flight:
    planner: str
    seed: int
    t: list[float]                 # capture times [s]
    eta: list[float]               # eta after each capture
    distance: float                # [m] horizontal, all UAVs
    violations: list[str] = field(default_factory=list)
    wall: float = 0.0

    def time_to(self, level: float) -> float | None:
        reached = [t for t, e in zip(self.t, self.eta) if e >= level]
        return reached[0] if reached else None

    def eta_at(self, t: float) -> float:
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        return float(self.eta[k]) if k >= 0 else 0.0


def mission(planner: str, seed: int, scenario: Path, duration: float):
    from sar_mission.mission_config import default_mission_path, load_mission

    config = load_mission(default_mission_path())
    config.planner = planner
    config.seed = seed
    config.terrain["seed"] = seed
    config.terrain["scenario_path"] = str(scenario)
    config.end_sim_time = duration
    config.end_endurance = False
    config.end_eta_target = max(LEVELS)
    return config


def fly_core_loop(planner: str, seed: int, scenario: str, duration: float) -> Flight:
    from sar_mission.core_loop import run_core_loop

    start = time.perf_counter()
    result = run_core_loop(mission(planner, seed, Path(scenario), duration))
    violations = []
    h_min, ceiling = result.limits["min_height_above_terrain"], result.limits["max_altitude"]
    for uav, low in result.min_height_above_terrain.items():
        if low < h_min - HEIGHT_TOLERANCE:
            violations.append(f"{uav}: {low:.2f} m above terrain (min {h_min:g})")
        if result.max_altitude[uav] > ceiling:
            violations.append(f"{uav}: altitude {result.max_altitude[uav]:.1f} m (ceiling {ceiling:g})")
        if result.max_outside_flight_area[uav] > 0.0:
            violations.append(f"{uav}: {result.max_outside_flight_area[uav]:.1f} m outside the flight area")
    return Flight(planner, seed, [t for t, _ in result.eta_samples], [e for _, e in result.eta_samples],
                  float(sum(result.distance_flown.values())), violations, time.perf_counter() - start)


def fly_graph(planner: str, seed: int, scenario: str, duration: float, out: Path) -> Flight:
    from sar_mission.harness import run_mission
    from sar_mission.mcap_data import load_run

    start = time.perf_counter()
    run_dir = out / f"seed{seed}" / planner
    result = run_mission(mission(planner, seed, Path(scenario), duration), run_dir, progress=False)
    if not result.ok:
        raise RuntimeError(f"{planner} seed {seed}: the mission failed: {result.reason}")
    run = load_run(run_dir / "mission.mcap")
    summary = result.summary or {}
    violations = [f"{v['uav']} {v['quantity']} {v['value']} beyond {v['bound']} {v['limit']}"
                  for v in summary.get("violations", [])]
    return Flight(planner, seed, [float(t) for t in run.status.t], [float(e) for e in run.status.eta],
                  float(summary.get("distance_flown_total_m", 0.0)), violations, time.perf_counter() - start)


# --- statistics and output ---------------------------------------------------------------
def interval(values: list[float]) -> tuple[float, float, float] | None:
    """(mean, low, high): the mean and its 95 % Student-t interval (None without values)."""
    if not values:
        return None
    from scipy import stats

    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / math.sqrt(len(values)))
    return mean, mean - half, mean + half


def fmt(ci: tuple[float, float, float] | None, unit: str = "", digits: int = 0) -> str:
    if ci is None:
        return "-"
    mean, low, high = ci
    if math.isnan(low):
        return f"{mean:.{digits}f}{unit}"
    return f"{mean:.{digits}f}{unit} [{low:.{digits}f}, {high:.{digits}f}]"


def table(flights: list[Flight], seeds: list[int], duration: float) -> tuple[list[str], dict]:
    by = {(f.planner, f.seed): f for f in flights}
    n = len(seeds)
    rows = [f"{'':<22}" + "".join(f"{p:>34}" for p in PLANNERS)]
    results: dict = {"seeds": seeds, "duration_s": duration, "planners": {}}
    for planner in PLANNERS:
        results["planners"][planner] = {}
    for level in LEVELS:
        cells = []
        for planner in PLANNERS:
            times = [by[planner, s].time_to(level) for s in seeds]
            reached = [t for t in times if t is not None]
            ci = interval(reached)
            not_reached = [by[planner, s].eta[-1] for s, t in zip(seeds, times) if t is None]
            cell = f"{fmt(ci, ' s')} ({len(reached)}/{n})"
            if not_reached:
                cell += f"; else eta {np.mean(not_reached):.3f}"
            cells.append(cell)
            results["planners"][planner][f"time_to_{level}"] = times
        rows.append(f"{f'time to eta {level}':<22}" + "".join(f"{c:>34}" for c in cells))
    for label, at in ((("eta at 600 s", 600.0),) if duration > 600.0 else ()) + (("eta at the end", duration),):
        cells = []
        for planner in PLANNERS:
            values = [by[planner, s].eta_at(at) for s in seeds]
            cells.append(fmt(interval(values), "", 3))
            results["planners"][planner][label.replace(" ", "_")] = values  # the end: duration or eta 0.8
        rows.append(f"{label:<22}" + "".join(f"{c:>34}" for c in cells))
    cells = []
    for planner in PLANNERS:
        values = [by[planner, s].distance / 1e3 for s in seeds]
        cells.append(fmt(interval(values), " km", 1))
        results["planners"][planner]["distance_km"] = values
    rows.append(f"{'distance flown':<22}" + "".join(f"{c:>34}" for c in cells))
    cells = []
    for planner in PLANNERS:
        found = [v for s in seeds for v in by[planner, s].violations]
        cells.append(str(len(found)))
        results["planners"][planner]["violations"] = found
    rows.append(f"{'limit violations':<22}" + "".join(f"{c:>34}" for c in cells))
    rows.append("")
    for level in LEVELS:
        ratios = [by["lawnmower", s].time_to(level) / by["hedac", s].time_to(level) for s in seeds
                  if by["lawnmower", s].time_to(level) is not None and by["hedac", s].time_to(level) is not None]
        results[f"ratio_lawnmower_hedac_time_to_{level}"] = ratios
        rows.append(f"time to eta {level}, lawnmower / HEDAC: {fmt(interval(ratios), '', 2)} "
                    f"({len(ratios)}/{n} seeds where both reach it)")
    at = min(600.0, duration)
    ratios = [by["lawnmower", s].eta_at(at) / by["hedac", s].eta_at(at) for s in seeds if by["hedac", s].eta_at(at) > 0]
    results[f"ratio_lawnmower_hedac_eta_at_{at:g}"] = ratios
    rows.append(f"eta at {at:g} s, lawnmower / HEDAC: {fmt(interval(ratios), '', 2)}")
    return rows, results


def plot(flights: list[Flight], duration: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0.0, duration, 601)
    fig, ax = plt.subplots(figsize=(8, 5))
    for planner, color in zip(PLANNERS, ("tab:red", "tab:blue")):
        curves = []
        for f in (f for f in flights if f.planner == planner):
            # After the eta target the mission stopped: the eta stays where it was.
            curves.append(np.interp(grid, [0.0, *f.t], [0.0, *f.eta]))
        curves = np.array(curves)
        ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), color=color, alpha=0.2,
                        label=f"{planner}: min-max over {len(curves)} seeds")
        ax.plot(grid, curves.mean(axis=0), color=color, label=f"{planner}: mean")
    for level in LEVELS:
        ax.axhline(level, color="grey", lw=0.7, ls="--")  # a mission ends at 0.8: its curve stays there
    ax.set_xlabel("time [s]")
    ax.set_ylabel("eta (probability of detection)")
    ax.set_xlim(0.0, duration)
    ax.set_ylim(0.0, 1.0)
    ax.legend(loc="upper left")
    ax.set_title("HEDAC vs lawnmower, eta(t) over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds (1, 2, ...)")
    parser.add_argument("--duration", type=float, default=4500.0, help="simulated seconds per mission")
    parser.add_argument("--zone-shift", type=float, default=150.0, help="largest shift of a zone [m]")
    parser.add_argument("--jobs", type=int, default=2, help="missions flown at once (processes)")
    parser.add_argument("--quick", action="store_true", help="2 seeds x 300 s (about a minute)")
    parser.add_argument("--graph", action="store_true", help="fly over DDS with run_mission (slow)")
    parser.add_argument("--out", type=Path, default=Path("runs/compare_planners"))
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.duration = 2, 300.0
    if args.seeds < 1 or not args.duration > 0 or args.jobs < 1 or args.zone_shift < 0:
        parser.error("--seeds and --jobs must be >= 1, --duration > 0, --zone-shift >= 0")
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(1, args.seeds + 1))
    scenarios = {s: str(moved_scenario(s, args.zone_shift, args.out)) for s in seeds}
    jobs = [(p, s) for s in seeds for p in PLANNERS]
    start = time.perf_counter()
    flights: list[Flight] = []
    print(f"[compare] {len(jobs)} missions of {args.duration:g} s, "
          f"{'over DDS (run_mission)' if args.graph else 'in the core loop'}, {args.jobs} at once", flush=True)
    if args.graph:  # one graph at a time: each is several processes already
        for p, s in jobs:
            flights.append(fly_graph(p, s, scenarios[s], args.duration, args.out))
            print(f"[compare] {p} seed {s}: eta {flights[-1].eta[-1]:.3f}, {flights[-1].wall:.0f} s wall", flush=True)
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = [pool.submit(fly_core_loop, p, s, scenarios[s], args.duration) for p, s in jobs]
            for future in futures:
                flights.append(future.result())
                f = flights[-1]
                print(f"[compare] {f.planner} seed {f.seed}: eta {f.eta[-1]:.3f} at {f.t[-1]:.0f} s, "
                      f"{f.distance / 1e3:.1f} km, {f.wall:.0f} s wall", flush=True)
    wall = time.perf_counter() - start
    rows, results = table(flights, seeds, args.duration)
    results["wall_s"] = wall
    results["path"] = "graph" if args.graph else "core_loop"
    print(f"\nHEDAC vs lawnmower, {len(seeds)} seeds, {args.duration:g} s each (mean [95 % interval] "
          f"over the seeds that reach a level, (reached/seeds)); {wall:.0f} s wall")
    print("\n".join(rows))
    plot(flights, args.duration, args.out / "eta_compare.png")
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    print(f"\nwrote {args.out / 'eta_compare.png'} and {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
