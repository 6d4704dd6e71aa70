"""Render what search_layout.json shows, from a run's MCAP, to one PNG (not a Foxglove screenshot).

There is no Foxglove app on the build machines, so the README's picture is drawn here with
matplotlib from the same standard topics the layout's panels read: the 3D panel seen from
above (/terrain/elevation_grid, /search/undetected_grid, /search/area_markers,
/planner/route_markers, /search/detection_markers), the Map panel (/uavN/fix), the plot of
/search/status.eta and the controller's last /uav0/controller/status.

    python docs/foxglove/render_layout.py RUN/mission.mcap docs/foxglove/search_layout.png
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

LAST_ONLY = {"/terrain/elevation_grid", "/search/undetected_grid", "/search/area_markers", "/planner/route_markers",
             "/search/detection_markers", "/uav0/controller/status"}
FIX = re.compile(r"^/(\w+)/fix$")


def read(mcap: Path) -> dict:
    last: dict = {}
    fixes: dict[str, list[tuple[float, float]]] = {}
    eta: list[tuple[float, float]] = []
    with AnyReader([mcap]) as reader:
        conns = [c for c in reader.connections
                 if c.topic in LAST_ONLY or c.topic == "/search/status" or FIX.match(c.topic)]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in LAST_ONLY:
                last[conn.topic] = msg
            elif conn.topic == "/search/status":
                eta.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, msg.eta))
            else:
                fixes.setdefault(FIX.match(conn.topic).group(1), []).append((msg.longitude, msg.latitude))
    return {"last": last, "fixes": fixes, "eta": np.array(eta).reshape(-1, 2)}


def grid_image(msg) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    info = msg.info
    cells = np.asarray(msg.data, dtype=np.int8).reshape(info.height, info.width).astype(float)
    cells[cells < 0] = np.nan
    x0, y0 = info.origin.position.x, info.origin.position.y
    return cells, (x0, x0 + info.width * info.resolution, y0, y0 + info.height * info.resolution)


def rgba(c) -> tuple[float, float, float, float]:
    return (c.r, c.g, c.b, c.a)


def render(mcap: Path, out: Path) -> None:
    data = read(mcap)
    last = data["last"]
    fig = plt.figure(figsize=(14, 9), dpi=110, facecolor="#202124")
    grid = fig.add_gridspec(2, 3, height_ratios=[2, 1], width_ratios=[1.6, 1, 0.0001])
    ax3d = fig.add_subplot(grid[0, 0])
    axmap = fig.add_subplot(grid[0, 1])
    axeta = fig.add_subplot(grid[1, 0])
    axtxt = fig.add_subplot(grid[1, 1])
    for ax in (ax3d, axmap, axeta, axtxt):
        ax.set_facecolor("#2b2c2f")
        ax.tick_params(colors="#cccccc")
        for spine in ax.spines.values():
            spine.set_color("#555555")
    # 3D panel from above: the grids as Foxglove colours them, then the markers
    if "/terrain/elevation_grid" in last:
        cells, extent = grid_image(last["/terrain/elevation_grid"])
        ax3d.imshow(cells, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=100)
    if "/search/undetected_grid" in last:
        cells, extent = grid_image(last["/search/undetected_grid"])
        overlay = np.zeros(cells.shape + (4,))
        overlay[..., 0], overlay[..., 1], overlay[..., 2] = 1.0, 0.23, 0.19
        overlay[..., 3] = np.nan_to_num(cells / 100.0) * 0.82
        ax3d.imshow(overlay, origin="lower", extent=extent)
    for topic in ("/search/area_markers", "/planner/route_markers", "/search/detection_markers"):
        for marker in getattr(last.get(topic), "markers", []):
            pts = np.array([[p.x, p.y] for p in marker.points]).reshape(-1, 2)
            if marker.type == 4 and len(pts):  # LINE_STRIP
                colour = (*rgba(marker.color)[:3], 1.0)  # on a flat picture, opaque lines
                ax3d.plot(pts[:, 0], pts[:, 1], color=colour, lw=max(marker.scale.x / 1.5, 1.2),
                          zorder=4 if marker.ns in ("routes", "trajectories") else 3,
                          linestyle="--" if marker.ns == "routes" else "-")
            elif marker.type == 7 and len(pts):  # SPHERE_LIST
                ax3d.scatter(pts[:, 0], pts[:, 1], s=28, color=rgba(marker.color), edgecolors="white", zorder=5,
                             label="detections")
            elif marker.type == 9:  # TEXT_VIEW_FACING
                ax3d.text(marker.pose.position.x, marker.pose.position.y, marker.text, color=rgba(marker.color),
                          ha="center", fontsize=9)
    ax3d.set_aspect("equal")
    handles = [plt.Line2D([], [], color="#1f77b4", label="trajectory"),
               plt.Line2D([], [], color="#1f77b4", linestyle="--", label="planned route"),
               plt.Line2D([], [], color="#ff3b30", lw=6, alpha=0.6, label="m (undetected density)")]
    if "/search/detection_markers" in last:
        handles.append(plt.Line2D([], [], marker="o", color="#1f77b4", mec="white", linestyle="", label="detections"))
    ax3d.legend(handles=handles, loc="lower left", fontsize=8)
    ax3d.set_title("3D (from above): terrain, m (red), zones, routes, trajectories, detections", color="white",
                   fontsize=10)
    # Map panel: the fixes in longitude/latitude
    for i, (uav, points) in enumerate(sorted(data["fixes"].items())):
        p = np.array(points)
        axmap.plot(p[:, 0], p[:, 1], color=plt.cm.tab10(i), lw=1.5, label=uav)
        axmap.plot(p[-1, 0], p[-1, 1], "o", color=plt.cm.tab10(i))
    axmap.set_title("Map: /uavN/fix (NavSatFix), lon/lat", color="white", fontsize=10)
    axmap.set_aspect(1 / np.cos(np.radians(np.mean(axmap.get_ylim()))))
    axmap.legend(fontsize=8)
    # Plot panel: eta(t)
    eta = data["eta"]
    if len(eta):
        axeta.plot(eta[:, 0], eta[:, 1], color="#0a84ff")
    axeta.set_title("Plot: /search/status.eta", color="white", fontsize=10)
    axeta.set_xlabel("simulated time [s]", color="#cccccc")
    axeta.grid(alpha=0.2)
    # Raw Messages panel: the controller's last status
    axtxt.axis("off")
    status = last.get("/uav0/controller/status")
    if status is not None:
        lines = [f"{status.name}: level {int.from_bytes(bytes([status.level]) if isinstance(status.level, int) else status.level, 'little')}  {status.message}"[:70]]
        lines += [f"  {kv.key}: {kv.value}"[:60] for kv in status.values[:14]]
        axtxt.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=8, color="#dddddd",
                   transform=axtxt.transAxes)
    axtxt.set_title("Raw Messages: /uav0/controller/status", color="white", fontsize=10)
    fig.suptitle(f"search_layout.json's panels rendered from {mcap.parent.name}/{mcap.name} with matplotlib "
                 "(docs/foxglove/render_layout.py), not a Foxglove screenshot", color="#ffcc00", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, facecolor=fig.get_facecolor())


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    render(Path(sys.argv[1]), Path(sys.argv[2]))
