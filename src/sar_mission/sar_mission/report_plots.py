"""Mission report, plots: trajectories over the terrain, eta(t), the final fields, each UAV's
motion against its limits, and Figure 14 (pure: no rclpy; matplotlib figures without pyplot)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LightSource, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from sar_common.presets import UavLimits
from sar_mission.mcap_data import AreaData, Raster, RunData
from sar_mission.report_metrics import ETA_LEVELS, Motion, horizontal_distance, time_to_level

DPI = 110
ZONE_COLOR = "#8e0152"  # zones share one colour, distinct from the trajectories and no-fly red


def _closed(poly: np.ndarray) -> np.ndarray:
    return np.vstack([poly, poly[:1]]) if len(poly) else poly


def _draw_area(ax, area: AreaData | None, zone_labels: bool = True) -> None:
    if area is None:
        return
    if len(area.flight_area):
        fa = _closed(area.flight_area)
        ax.plot(fa[:, 0], fa[:, 1], "k--", lw=1.4, label="flight area")
    first = True
    for zone in area.zones:
        if not len(zone.polygon):
            continue
        pz = _closed(zone.polygon)
        ax.plot(pz[:, 0], pz[:, 1], "-", color=ZONE_COLOR, lw=1.6, label="search zones" if first else None)
        first = False
        if zone_labels:
            c = zone.polygon.mean(axis=0)
            ax.text(c[0], c[1], zone.name, color=ZONE_COLOR, fontsize=11, fontweight="bold", ha="center", va="center")
    for j, nf in enumerate(area.no_fly_zones):
        if len(nf) >= 3:
            ax.add_patch(PolygonPatch(nf, closed=True, fill=False, hatch="//", edgecolor="red", lw=1.2,
                                      label="no-fly zone" if j == 0 else None))


def _hillshade(ax, fig, terrain: Raster) -> None:
    z = terrain.values
    finite = np.isfinite(z)
    if not finite.any():
        return
    vmin, vmax = float(np.nanmin(z)), float(np.nanmax(z))
    if vmax - vmin < 1e-6:
        vmax = vmin + 1.0
    filled = np.where(finite, z, np.nanmean(z))
    cmap = colormaps["gist_earth"]
    ls = LightSource(azdeg=315, altdeg=45)
    # LightSource takes row 0 as the top (north) edge; our rows start in the south.
    rgb = ls.shade(np.flipud(filled), cmap=cmap, vmin=vmin, vmax=vmax, blend_mode="soft",
                   dx=terrain.grid.resolution, dy=terrain.grid.resolution, vert_exag=2.0)
    rgb[..., 3] = np.flipud(finite).astype(float)
    x0, x1, y0, y1 = terrain.grid.extent
    ax.imshow(rgb, origin="upper", extent=(x0, x1, y0, y1), interpolation="bilinear", zorder=0)
    fig.colorbar(ScalarMappable(Normalize(vmin, vmax), cmap), ax=ax, shrink=0.8,
                 label="terrain elevation, map z [m]")


def plot_trajectories(run: RunData, path: Path) -> None:
    """Every UAV's track over the hill-shaded terrain, the flight area, zones and no-fly zones."""
    fig = Figure(figsize=(9, 8.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    if run.terrain is not None:
        _hillshade(ax, fig, run.terrain)
    _draw_area(ax, run.area)
    colors = colormaps["tab10"]
    xs, ys = [0.0], [0.0]
    for i, uav in enumerate(run.uav_ids):
        tr = run.tracks.get(uav)
        if tr is None or len(tr) == 0:
            continue
        p = tr.position
        d = horizontal_distance(p)
        color = colors(i % 10)
        ax.plot(p[:, 0], p[:, 1], "-", color=color, lw=1.3, label=f"{uav} ({d / 1000:.2f} km)")
        ax.plot(p[0, 0], p[0, 1], "o", color=color, mec="k", ms=6)
        ax.plot(p[-1, 0], p[-1, 1], "s", color=color, mec="k", ms=6)
        xs.extend(p[:, 0])
        ys.extend(p[:, 1])
    ax.plot(0.0, 0.0, "*", color="yellow", mec="k", ms=16, label="home", zorder=5)
    if run.area is not None and len(run.area.flight_area):
        xs.extend(run.area.flight_area[:, 0])
        ys.extend(run.area.flight_area[:, 1])
    x_lo, x_hi, y_lo, y_hi = min(xs), max(xs), min(ys), max(ys)
    pad = 0.05 * max(x_hi - x_lo, y_hi - y_lo, 10.0)
    ax.set_xlim(x_lo - pad, x_hi + pad)
    ax.set_ylim(y_lo - pad, y_hi + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"UAV trajectories ({run.sim_duration:.0f} s of sim time; o start, \u25a0 end)")
    # below the map, so it never hides a trajectory
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4, fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.savefig(path)


def plot_eta(curves: Sequence[tuple[str, RunData]], path: Path) -> None:
    """eta(t) of each (label, run), dots where it reaches ``ETA_LEVELS``."""
    fig = Figure(figsize=(8, 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    colors = colormaps["tab10"]
    for level in ETA_LEVELS:
        ax.axhline(level, color="0.5", ls=":", lw=1)
    for i, (label, run) in enumerate(curves):
        st = run.status
        if st is None:
            continue
        t = st.t - run.t_start
        ax.plot(t, st.eta, "-", color=colors(i % 10), lw=1.8, label=f"{label} (final \u03b7 = {st.eta[-1]:.3f})")
        for level in ETA_LEVELS:
            tl = time_to_level(st.t, st.eta, level, run.t_start)
            if tl is not None:
                ax.plot(tl, level, "o", color=colors(i % 10), ms=5)
    ax.set_xlabel("mission time [s]")
    ax.set_ylabel("detection probability \u03b7 [-]")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlim(left=0.0)
    ax.set_title("Search effectiveness \u03b7(t) (eq. 4); dots: \u03b7 = 0.5 and 0.8")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no /search/status recorded", ha="center", va="center", transform=ax.transAxes)
    fig.savefig(path)


def _field_panel(fig, ax, field: Raster | None, title: str, cmap: str, area: AreaData | None) -> None:
    if field is None or not np.isfinite(field.values).any():
        ax.text(0.5, 0.5, f"{title}:\nnot recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    values = np.ma.masked_invalid(field.values)
    rows = np.nonzero(np.isfinite(field.values).any(axis=1))[0]
    cols = np.nonzero(np.isfinite(field.values).any(axis=0))[0]
    g = field.grid
    img = ax.imshow(values, origin="lower", extent=g.extent, cmap=cmap, interpolation="nearest")
    ax.set_xlim(g.origin_x + cols[0] * g.resolution, g.origin_x + (cols[-1] + 1) * g.resolution)
    ax.set_ylim(g.origin_y + rows[0] * g.resolution, g.origin_y + (rows[-1] + 1) * g.resolution)
    _draw_area(ax, area, zone_labels=False)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"{title} (t = {field.stamp:.0f} s)")
    fig.colorbar(img, ax=ax, shrink=0.8, label=f"{field.field_name or title} [{field.units or '-'}]")


def plot_fields(run: RunData, path: Path) -> None:
    """The final coverage beside the final HEDAC potential (the undetected density without one)."""
    fig = Figure(figsize=(13, 5.8), dpi=DPI, layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    _field_panel(fig, ax1, run.coverage, "final coverage", "viridis", run.area)
    if run.potential is not None:
        _field_panel(fig, ax2, run.potential, "final HEDAC potential u", "magma", run.area)
    else:
        _field_panel(fig, ax2, run.undetected, "final undetected density m", "magma", run.area)
    # Outlines crowd small panels: one legend is enough.
    handles, labels = ax1.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.savefig(path)


# plot_motion's kinematic panels: (Motion times, values, colour, legend, y label, smallest y span,
# its Table 2 limits as (UavLimits field, legend, colour)); the height panel comes last.
_MOTION_PANELS = (
    ("t_v", "v_h", "tab:blue", "horizontal speed", "$v_h$ [m/s]", 1.0,
     (("horizontal_speed_max", "$v_{h,max}$", "red"),)),
    ("t_v", "v_z", "tab:green", "vertical speed", "$v_v$ [m/s]", 1.0,
     (("vertical_speed_max", "$v_{v,max}$", "red"), ("vertical_speed_min", "$v_{v,min}$", "purple"))),
    ("t_a", "a_h", "tab:orange", "$d|v_h|/dt$", "$a_h$ [m/s$^2$]", 0.5,
     (("horizontal_accel_max", "$a_{h,max}$", "red"), ("horizontal_accel_min", "$a_{h,min}$", "purple"))),
    ("t_a", "a_z", "tab:brown", "vertical acceleration", "$a_v$ [m/s$^2$]", 0.5,
     (("vertical_accel_max", "$a_{v,max}$", "red"), ("vertical_accel_min", "$a_{v,min}$", "purple"))),
)
HEIGHT_PANEL_SPAN = 5.0  # [m]


def _limit_line(ax, value: float | None, label: str, color: str) -> None:
    if value is not None and math.isfinite(value):
        ax.axhline(value, color=color, ls="--", lw=1.2, label=label)


def plot_motion(uav: str, m: Motion, lim: UavLimits | None, h_min: float | None, goal: float | None,
                path: Path, t0: float = 0.0) -> None:
    """Speeds, accelerations and height above terrain of one UAV against its limits."""
    fig = Figure(figsize=(11, 11), dpi=DPI, layout="constrained")
    axes = fig.subplots(len(_MOTION_PANELS) + 1, 1, sharex=True)
    for ax, (times, values, color, label, ylabel, _, limits) in zip(axes, _MOTION_PANELS):
        ax.plot(getattr(m, times) - t0, getattr(m, values), lw=1, color=color, label=label)
        for field, limit_label, limit_color in limits:
            _limit_line(ax, getattr(lim, field) if lim else None, limit_label, limit_color)
        ax.set_ylabel(ylabel)
    ax = axes[-1]
    if m.height is not None:
        ax.plot(m.t - t0, m.height, lw=1.2, color="tab:blue", label="height above terrain")
    else:
        ax.text(0.5, 0.5, "no terrain recorded", ha="center", va="center", transform=ax.transAxes)
    _limit_line(ax, h_min, "$h_{min}$", "red")
    _limit_line(ax, goal, "goal height", "green")
    ax.set_ylabel("$h$ [m]")
    ax.set_xlabel("mission time [s]")
    # A constant signal would otherwise be drawn as magnified rounding noise.
    for ax, span in zip(axes, [panel[5] for panel in _MOTION_PANELS] + [HEIGHT_PANEL_SPAN]):
        lo, hi = ax.get_ylim()
        if hi - lo < span:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    axes[0].set_ylim(bottom=0.0)
    title = f"{uav}" + (f" ({lim.name})" if lim else "") + ": motion from odometry finite differences"
    fig.suptitle(title)
    fig.savefig(path)


def plot_figure14(evaluation: dict, status_t: np.ndarray | None, status_eta: np.ndarray | None, t0: float,
                  t_end: float, path: Path) -> Figure:
    """Figure 14: predicted eta(t) and the fraction of people detected, on the same axes (saved to
    ``path``; the figure is returned so that what it shows can be checked)."""
    fig = Figure(figsize=(8, 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    if status_t is not None and len(status_t):
        ax.plot(np.asarray(status_t) - t0, status_eta, "-", color="tab:blue", lw=1.8,
                label="predicted \u03b7(t) (eq. 4)")
    times = np.asarray(evaluation["detected_fraction"]["t_s"], dtype=float)
    frac = np.asarray(evaluation["detected_fraction"]["fraction"], dtype=float)
    span = max(float(t_end - t0), float(times.max()) if times.size else 0.0)
    ax.step(np.concatenate(([0.0], times, [span])), np.concatenate(([0.0], frac, [frac[-1] if frac.size else 0.0])),
            where="post", color="tab:red", lw=1.8,
            label=f"people detected by YOLO ({evaluation['tp']} of {evaluation['people']})")
    if times.size:
        ax.plot(times, frac, "o", color="tab:red", ms=5, label="first detection of a person")
    precision = evaluation.get("precision")
    ax.set_title(f"Figure 14: \u03b7(t) and detected fraction (match within {evaluation['match_radius_m']:g} m; "
                 f"precision {precision:.2f})" if precision is not None else
                 f"Figure 14: \u03b7(t) and detected fraction (match within {evaluation['match_radius_m']:g} m)",
                 fontsize=10)
    ax.set_xlabel("mission time [s]")
    ax.set_ylabel("\u03b7 / fraction of people detected [-]")
    top = max(0.05, float(np.nanmax(np.asarray(status_eta, dtype=float))) if status_eta is not None and len(status_eta)
              else 0.0, float(frac.max()) if frac.size else 0.0)
    ax.set_ylim(0.0, min(1.02, 1.15 * top))
    ax.set_xlim(0.0, span if span > 0 else 1.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    fig.savefig(path)
    return fig
