"""Simulated nadir camera: orthophoto-like ground texture and people seen from above.

``render_image`` renders what a pinhole camera (the convention of
``coverage_tracker.sensing``: optical x = image right, y = image down, top of a nadir
image along the heading) sees at its capture pose: every pixel's ray meets the DEM at
its first intersection (:func:`ground_points`: cast exactly on a lattice, interpolated
and refined on each ray between, cast exactly at occlusion edges, so terrain occlusion
is exact), and the colour is evaluated at the ray's ground point. Perspective and GSD therefore follow from the geometry itself
(eqs. 7 and 8 at the nadir of flat ground).

Ground texture (a pure function of the ENU position and a seed, so neighbouring and
repeated images agree): low-frequency land cover of bare karst limestone and grass,
low shrubs, tree crowns with their cast shadows, and winding paths, plus fine grain.
Octaves finer than two pixels are replaced by their mean (no aliasing at coarse GSD).

People are flat top-view figures on the ground (shoulders and head about 0.5 m across,
or lying/sitting bodies), several clothing colours, with a cast shadow from the sun;
tree and shrub canopies are drawn over them (partial occlusion by vegetation).

Ground truth (:class:`PersonView`) per person: in the FOV, terrain line of sight (the
same test as the coverage model: ``sensing.line_of_sight``), visible fraction of the
body's pixels and the pixel box of the visible part; ``labelled`` marks those a
detector should find (``visible_fraction >= MIN_VISIBLE_FRACTION`` and at least
``MIN_VISIBLE_PIXELS`` pixels).

The default scenario's people (:func:`scenario_people`) follow the paper's experiment:
78 people spread uniformly over zones A, B and C in proportion to Table 5, plus the
operators at the home point; :func:`people_positions` lets them walk slowly back and
forth along a straight line (bounded, so they stay in their zone's surroundings).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec
from coverage_tracker.sensing import _as_rotation, footprint_window, line_of_sight, nadir_optical_rotation

MIN_VISIBLE_FRACTION = 0.35
MIN_VISIBLE_PIXELS = 4
DEFAULT_PEOPLE = 78
DEFAULT_OPERATORS = 2
_U32 = np.uint64(0xFFFFFFFF)

CLOTHING = np.array(  # RGB, SAR-typical mix: bright jackets and dull outdoor wear
    [
        [200, 30, 30], [230, 120, 20], [235, 210, 40], [40, 70, 170], [30, 120, 200],
        [60, 60, 60], [20, 20, 25], [90, 110, 60], [120, 80, 50], [220, 220, 215],
        [150, 40, 120], [40, 150, 90],
    ],
    dtype=np.float32,
)
HAIR = np.array([[30, 25, 20], [70, 50, 30], [150, 120, 70], [110, 110, 105], [160, 30, 30]], dtype=np.float32)
POSES = ("standing", "sitting", "lying")


def nadir_rotation(yaw: float) -> np.ndarray:
    """Optical rotation of a nadir camera at heading ``yaw`` (``sensing.nadir_optical_rotation``)."""
    return nadir_optical_rotation(yaw)


# --------------------------------------------------------------------------- noise
def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic per-lattice-point value in [0, 1) (integer hash, no state)."""
    h = (ix.astype(np.int64).astype(np.uint64) * np.uint64(374761393)
         + iy.astype(np.int64).astype(np.uint64) * np.uint64(668265263)
         + np.uint64((seed * 2654435761) & 0xFFFFFFFF)) & _U32
    h = ((h ^ (h >> np.uint64(13))) * np.uint64(1274126177)) & _U32
    h = h ^ (h >> np.uint64(16))
    return (h.astype(np.float64) / 4294967296.0).astype(np.float32)


def value_noise(x: np.ndarray, y: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1) with feature size ``scale`` metres.

    The lattice values are hashed once over the points' lattice box and gathered (four
    lookups per point instead of four hashes); sparse points far apart hash directly.
    The arithmetic runs in place (an image's worth of temporaries costs as much as the
    operations), in the order of ``a + (b - a) tx`` blended by ``1 - ty`` and ``ty``.
    """
    fx = np.asarray(x, dtype=np.float64) / scale
    fy = np.asarray(y, dtype=np.float64) / scale
    if fx.size == 0:
        return np.zeros(fx.shape, dtype=np.float32)
    ix, iy = np.floor(fx), np.floor(fy)
    tx = np.subtract(fx, ix, out=fx).astype(np.float32)
    ty = np.subtract(fy, iy, out=fy).astype(np.float32)
    for t in (tx, ty):  # smoothstep t * t * (3 - 2 t)
        s = 2 * t
        np.subtract(3, s, out=s)
        t *= t
        t *= s
    ix0, iy0 = int(ix.min()), int(iy.min())
    nx, ny = int(ix.max()) - ix0 + 2, int(iy.max()) - iy0 + 2
    if nx * ny <= 4 * fx.size + 4096:
        lattice = _hash01(np.arange(ix0, ix0 + nx, dtype=np.int64)[None, :],
                          np.arange(iy0, iy0 + ny, dtype=np.int64)[:, None], seed).ravel()
        iy -= iy0
        ix -= ix0
        flat = iy.astype(np.intp)
        flat *= nx
        flat += ix.astype(np.intp)
        a = lattice.take(flat)
        flat += 1
        b = lattice.take(flat)
        flat += nx - 1
        c = lattice.take(flat)
        flat += 1
        d = lattice.take(flat)
    else:
        ix, iy = ix.astype(np.int64), iy.astype(np.int64)
        a = _hash01(ix, iy, seed)
        b = _hash01(ix + 1, iy, seed)
        c = _hash01(ix, iy + 1, seed)
        d = _hash01(ix + 1, iy + 1, seed)
    b -= a
    b *= tx
    b += a            # along x at the lower row
    d -= c
    d *= tx
    d += c            # along x at the upper row
    np.subtract(1, ty, out=tx)
    b *= tx
    d *= ty
    b += d
    return b


def _upsampler(full: tuple[int, int], factor: int):
    """Rows/cols of a grid subsampled every ``factor`` (last row/col kept) and the linear
    interpolation back to the full grid."""
    h, w = full
    rows = np.unique(np.append(np.arange(0, h, factor), h - 1))
    cols = np.unique(np.append(np.arange(0, w, factor), w - 1))

    def axis(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.searchsorted(points, np.arange(n), side="right") - 1, 0, len(points) - 2)
        return i, ((np.arange(n) - points[i]) / (points[i + 1] - points[i])).astype(np.float32)

    (ri, rw), (ci, cw) = axis(rows, h), axis(cols, w)

    def up(sub: np.ndarray) -> np.ndarray:
        across = sub[:, ci] * (1 - cw) + sub[:, ci + 1] * cw
        return across[ri] * (1 - rw)[:, None] + across[ri + 1] * rw[:, None]

    return rows, cols, up


def _octave_factor(s: float, pixel: float, shape: tuple[int, ...]) -> int:
    """Subsampling of an octave of feature size ``s`` on an image grid: a power of 2 up to 16
    with at least 4 samples per feature (bilinear upsampling of a smooth field is then
    within a few per cent of the field); 1 for points that are not an image grid."""
    if len(shape) != 2 or min(shape) < 32:
        return 1
    f = 1
    while f < 16 and s >= 8.0 * f * pixel:
        f *= 2
    return f


def fbm(x: np.ndarray, y: np.ndarray, scale: float, octaves: int, seed: int, pixel: float) -> np.ndarray:
    """Fractal noise in [0, 1); octaves finer than two pixels contribute their mean (anti-aliasing).

    On an image grid of ground points the coarse octaves are evaluated on a subsampled
    grid and interpolated back (they are smooth over many pixels): the texture's cost is
    that of its fine octaves.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    total = np.zeros(x.shape, dtype=np.float32)
    norm = 0.0
    amp = 1.0
    groups: dict[int, list[tuple[float, float, int]]] = {}
    for k in range(octaves):
        s = scale / (2.0 ** k)
        if s >= 2.0 * pixel:
            groups.setdefault(_octave_factor(s, pixel, x.shape), []).append((s, amp, k))
        else:
            total += amp * 0.5
        norm += amp
        amp *= 0.5
    for f, octs in groups.items():
        if f == 1:
            for s, a, k in octs:
                octave = value_noise(x, y, s, seed + 101 * k)
                octave *= a
                total += octave
            continue
        rows, cols, up = _upsampler(x.shape, f)
        xs, ys = x[np.ix_(rows, cols)], y[np.ix_(rows, cols)]
        part = sum(a * value_noise(xs, ys, s, seed + 101 * k) for s, a, k in octs)
        total += up(part)
    return total / norm


# --------------------------------------------------------------------------- ground texture
@dataclass(frozen=True)
class Sun:
    azimuth: float = math.radians(135.0)    # ENU direction the light comes from (0 = east, ccw)
    elevation: float = math.radians(45.0)

    def shadow_direction(self) -> np.ndarray:
        """Unit ENU ground direction in which shadows fall (away from the sun)."""
        return -np.array([math.cos(self.azimuth), math.sin(self.azimuth)])


def tree_crowns(x: np.ndarray, y: np.ndarray, seed: int, pixel: float) -> np.ndarray:
    """Tree crown mask at ground points (denser where a 60 m field says so)."""
    density = value_noise(x, y, 60.0, seed + 7)
    return fbm(x, y, 5.0, 3, seed + 11, pixel) > (0.80 - 0.22 * density)


def vegetation(x: np.ndarray, y: np.ndarray, seed: int, pixel: float) -> tuple[np.ndarray, np.ndarray]:
    """(tree crown mask, shrub mask) at ground points; canopies occlude people."""
    trees = tree_crowns(x, y, seed, pixel)
    s = fbm(x, y, 1.6, 3, seed + 13, pixel)
    shrubs = (s > 0.70) & ~trees
    return trees, shrubs


def ground_colour(x: np.ndarray, y: np.ndarray, seed: int, pixel: float, sun: Sun) -> tuple[np.ndarray, np.ndarray]:
    """RGB float32 ``(..., 3)`` of the bare ground with vegetation, and the canopy mask."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    cover = fbm(x, y, 30.0, 3, seed + 1, pixel)
    grain = fbm(x, y, 0.8, 6, seed + 2, pixel)       # 0.8 m down to 2.5 cm
    rock_w = np.clip((cover - 0.48) / 0.08, 0, 1)[..., None]
    tone = fbm(x, y, 6.0, 2, seed + 3, pixel)[..., None]
    # col = grass (0.8 + 0.4 grain) (1 - rock_w) + rock rock_w, in place (an image's
    # temporaries cost as much as the arithmetic), each product in the formula's order
    col = np.array([92, 118, 58], np.float32) * (1 - tone)
    col += np.array([150, 145, 85], np.float32) * tone                   # grass
    col *= 0.8 + 0.4 * grain[..., None]
    col *= 1 - rock_w
    rock = np.array([178, 176, 168], np.float32) * (0.75 + 0.5 * grain[..., None])
    rock *= rock_w
    col += rock
    # Karst cracks: thin dark lines where a noise field crosses its median.
    crack = np.abs(fbm(x, y, 1.5, 3, seed + 4, pixel) - 0.5) < 0.015
    col[crack & (rock_w[..., 0] > 0.5)] *= 0.55
    # Paths: a band around an iso-line of a large-scale field.
    p = fbm(x, y, 45.0, 2, seed + 5, pixel)
    path = np.abs(p - 0.5) < 0.008
    col[path] = np.array([165, 145, 115], np.float32) * (0.85 + 0.3 * grain[path][..., None])
    trees, shrubs = vegetation(x, y, seed, pixel)
    # Tree shadows: the crown mask seen from the shadow's end (crowns about 5 m high).
    sd = sun.shadow_direction() * (5.0 / math.tan(sun.elevation))
    shade = tree_crowns(x - sd[0], y - sd[1], seed, pixel)  # shrubs cast none
    col[shade & ~trees] *= 0.5
    leaf = fbm(x, y, 0.6, 4, seed + 6, pixel)
    # trees and shrubs are disjoint: each coloured where it is only
    col[trees] = np.array([30, 62, 28], np.float32) * (0.6 + 0.8 * leaf[trees])[:, None]
    col[shrubs] = np.array([62, 88, 40], np.float32) * (0.6 + 0.8 * leaf[shrubs])[:, None]
    return col, trees | shrubs


# --------------------------------------------------------------------------- people
@dataclass(frozen=True)
class Person:
    """One person on the ground; ``walk_*`` describes a slow bounded back-and-forth walk."""

    x: float
    y: float
    heading: float = 0.0            # [rad] ENU direction the body faces
    pose: str = "standing"
    clothing: int = 0               # index into CLOTHING (top)
    trousers: int = 5               # index into CLOTHING (legs)
    hair: int = 0
    walk_amplitude: float = 0.0     # [m]
    walk_period: float = 600.0      # [s]
    walk_phase: float = 0.0         # [rad]
    zone: str = ""

    def position(self, t: float) -> tuple[float, float]:
        if self.walk_amplitude <= 0.0:
            return self.x, self.y
        s = self.walk_amplitude * math.sin(2 * math.pi * t / self.walk_period + self.walk_phase)
        return self.x + s * math.cos(self.heading), self.y + s * math.sin(self.heading)


def random_person(rng: np.random.Generator, x: float, y: float, zone: str = "", walking: float = 0.0) -> Person:
    pose = POSES[int(rng.choice(3, p=[0.6, 0.25, 0.15]))]
    walk = float(rng.uniform(0.0, walking)) if pose == "standing" else 0.0
    return Person(
        x=float(x), y=float(y), heading=float(rng.uniform(-math.pi, math.pi)), pose=pose,
        clothing=int(rng.integers(len(CLOTHING))), trousers=int(rng.integers(len(CLOTHING))),
        hair=int(rng.integers(len(HAIR))), walk_amplitude=walk, walk_period=float(rng.uniform(300, 900)),
        walk_phase=float(rng.uniform(0, 2 * math.pi)), zone=zone,
    )


def scenario_people(scenario, seed: int = 0, total: int = DEFAULT_PEOPLE, operators: int = DEFAULT_OPERATORS,
                    walking: float = 15.0) -> list[Person]:
    """The paper's experiment: ``total`` people uniformly in the zones in proportion to their
    expected counts (Table 5; largest-remainder rounding), plus ``operators`` at home (0, 0).

    ``scenario`` is a ``terrain_server.scenario.Scenario`` (zones with ENU polygons).
    ``walking`` is the largest walk amplitude [m] (0 = everyone still).
    """
    from shapely.geometry import Point, Polygon

    if total < 0 or operators < 0:
        raise ValueError("people counts must be >= 0")
    rng = np.random.default_rng(seed)
    weights = np.array([z.people for z in scenario.zones], dtype=float)
    if weights.sum() <= 0:
        raise ValueError("scenario zones have no expected people")
    exact = total * weights / weights.sum()
    counts = np.floor(exact).astype(int)
    for i in np.argsort(-(exact - counts))[: total - counts.sum()]:
        counts[i] += 1
    people: list[Person] = []
    for zone, n in zip(scenario.zones, counts):
        poly = Polygon(zone.polygon)
        x0, y0, x1, y1 = poly.bounds
        placed = 0
        while placed < n:
            px, py = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if poly.contains(Point(px, py)):
                people.append(random_person(rng, px, py, zone.name, walking))
                placed += 1
    for k in range(operators):
        a = 2 * math.pi * k / max(operators, 1)
        p = random_person(rng, 2.0 * math.cos(a), 2.0 * math.sin(a), "home", 0.0)
        people.append(replace(p, pose="standing"))
    return people


def people_positions(people, t: float = 0.0) -> np.ndarray:
    """(n, 2) ENU ground positions of the people at time ``t`` [s]."""
    return np.array([p.position(t) for p in people], dtype=float).reshape(-1, 2)


def _body(pose: str, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(torso, legs, head) masks in body coordinates: a forward, b left [m]."""
    if pose == "standing":
        torso = (a / 0.13) ** 2 + (b / 0.24) ** 2 <= 1.0
        head = (a - 0.02) ** 2 + b ** 2 <= 0.10 ** 2
        legs = ((a - 0.12) / 0.09) ** 2 + (b / 0.17) ** 2 <= 1.0  # feet/toes peeking out in front
        return torso & ~head, legs & ~torso, head
    if pose == "sitting":
        torso = ((a + 0.05) / 0.15) ** 2 + (b / 0.23) ** 2 <= 1.0
        head = (a + 0.05) ** 2 + b ** 2 <= 0.10 ** 2
        legs = (a > 0.05) & (a < 0.55) & (np.abs(b) < 0.17)
        return torso & ~head, legs & ~torso, head
    # lying: along a, head at a = +0.75
    torso = (a > -0.05) & (a < 0.62) & (np.abs(b) < 0.22 - 0.05 * (a < 0.1))
    legs = (a >= -0.85) & (a <= -0.05) & (np.abs(b) < 0.17)
    head = (a - 0.73) ** 2 + b ** 2 <= 0.11 ** 2
    return torso & ~head, legs, head


_HEIGHTS = {"standing": 1.7, "sitting": 0.9, "lying": 0.25}


# --------------------------------------------------------------------------- rendering
@dataclass(frozen=True)
class PersonView:
    """Ground truth of one person in one image."""

    index: int
    position: tuple[float, float, float]   # ENU at capture time
    in_fov: bool
    line_of_sight: bool
    visible_fraction: float                # of the body's in-image pixels not under canopy
    box: tuple[float, float, float, float] | None  # visible pixels' box (x_min, y_min, x_max, y_max)
    gsd_cm: float                          # GSD at the person's slant range [cm/px]

    @property
    def labelled(self) -> bool:
        return self.box is not None and self.visible_fraction >= MIN_VISIBLE_FRACTION


@dataclass(frozen=True)
class RenderResult:
    image: np.ndarray                      # (H, W, 3) uint8 RGB
    people: list[PersonView]
    spec: CameraSpec                       # the (downscaled) camera actually rendered
    ground: np.ndarray                     # (H, W, 3) ENU ground point of each pixel (NaN: no ground)

    def labels(self) -> list[tuple[float, float, float, float]]:
        return [p.box for p in self.people if p.labelled]


def scaled_spec(spec: CameraSpec, downscale: float) -> CameraSpec:
    """Same FOV, resolution divided by ``downscale`` (>= 1) for fast simulation."""
    if not (np.isfinite(downscale) and downscale >= 1.0):
        raise ValueError(f"downscale must be >= 1, got {downscale}")
    return replace(spec, image_width=max(1, int(round(spec.image_width / downscale))),
                   image_height=max(1, int(round(spec.image_height / downscale))))


RAY_BLOCK = 8            # [px] lattice of exactly cast rays; the pixels between are interpolated
RAY_TOLERANCE = 0.01     # [m] height gap to the DEM an interpolated pixel's ground point may keep
_RAY_SPREAD = 2.0        # [m] range spread over a lattice cell beyond which it is cast exactly (edges)


def ground_points(grid: GridSpec, elevation: np.ndarray, cam: np.ndarray, rotation: np.ndarray, spec: CameraSpec,
                  z_bounds: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) first ray-DEM intersection of every pixel centre (NaN: none), (H, W) valid).

    Rays are cast exactly (``camera_geometry.intersect_dem``) on a lattice every
    ``RAY_BLOCK`` pixels; between them the range is interpolated and refined along each
    pixel's own ray by Newton steps on the height gap where it is off the surface. A pixel whose lattice cell
    has an invalid corner, a range spread above ``_RAY_SPREAD`` (an occlusion edge or a
    cliff) or a gap left above ``RAY_TOLERANCE`` is cast exactly, so occlusion stays exact.
    """
    from coverage_tracker.camera_geometry import intersect_dem, pixel_rays  # one ray convention

    w, h = spec.image_width, spec.image_height
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    dirs = pixel_rays(uu.ravel(), vv.ravel(), spec, rotation).reshape(h, w, 3)
    if min(w, h) < 2 * RAY_BLOCK:
        pts, ok = intersect_dem(grid, elevation, cam, dirs.reshape(-1, 3), z_bounds=z_bounds)
        return pts.reshape(h, w, 3), ok.reshape(h, w)
    rows, cols, up = _upsampler((h, w), RAY_BLOCK)
    lattice, ok_l = intersect_dem(grid, elevation, cam, dirs[np.ix_(rows, cols)].reshape(-1, 3), z_bounds=z_bounds)
    t_l = np.where(ok_l, np.linalg.norm(lattice - cam, axis=1), np.nan).reshape(len(rows), len(cols))
    # per lattice cell: all four corners valid and a small range spread
    corners = np.stack((t_l[:-1, :-1], t_l[:-1, 1:], t_l[1:, :-1], t_l[1:, 1:]))
    finite = np.all(np.isfinite(corners), axis=0)
    corners = np.nan_to_num(corners)
    smooth = finite & (corners.max(axis=0) - corners.min(axis=0) <= _RAY_SPREAD)
    ri = np.clip(np.searchsorted(rows, np.arange(h), side="right") - 1, 0, len(rows) - 2)
    ci = np.clip(np.searchsorted(cols, np.arange(w), side="right") - 1, 0, len(cols) - 2)
    good = smooth[np.ix_(ri, ci)]
    t = up(np.nan_to_num(t_l)).astype(np.float64)
    flat_t = t.reshape(-1)
    # the rays' components, contiguous: the first gap takes nearly every pixel
    dx, dy, dz = (np.ascontiguousarray(dirs[..., k]).reshape(-1) for k in range(3))

    def gap(tt: np.ndarray, where: np.ndarray) -> np.ndarray:
        """Height of the points at ranges ``tt`` along the rays ``where`` above the DEM."""
        if where.size == dx.size:  # every pixel: no gather
            ex, ey, ez = dx, dy, dz
        else:
            ex, ey, ez = dx.take(where), dy.take(where), dz.take(where)
        z = tt * ez
        z += cam[2]
        return z - grid.sample_bilinear(elevation, cam[0] + tt * ex, cam[1] + tt * ey)

    # Linear interpolation of the range is second-order exact on smooth ground: only the
    # pixels it leaves off the surface take Newton steps along their ray.
    todo = np.flatnonzero(good.ravel())
    g = gap(flat_t[todo], todo)
    for _ in range(3):
        off = np.abs(g) > RAY_TOLERANCE
        todo, g = todo[off], g[off]
        if not todo.size:
            break
        eps = 0.01
        slope = (gap(flat_t[todo] + eps, todo) - g) / eps
        with np.errstate(invalid="ignore", divide="ignore"):
            flat_t[todo] = np.where(slope < -1e-6, flat_t[todo] - g / slope, flat_t[todo])
        g = gap(flat_t[todo], todo)
    good.ravel()[todo[np.abs(g) > RAY_TOLERANCE]] = False
    ground = cam + t[..., None] * dirs
    good &= grid.contains(ground[..., 0], ground[..., 1])
    ground[~good] = np.nan
    redo = np.flatnonzero(~good.ravel())
    if redo.size:
        pts, ok = intersect_dem(grid, elevation, cam, dirs.reshape(-1, 3)[redo], z_bounds=z_bounds)
        flat = ground.reshape(-1, 3)
        flat[redo] = pts
        good.ravel()[redo] = ok
    return ground, good


def render_image(
    grid: GridSpec,
    elevation: np.ndarray,
    camera_position,
    spec: CameraSpec,
    *,
    yaw: float = 0.0,
    orientation=None,
    people=(),
    time: float = 0.0,
    seed: int = 0,
    downscale: float = 1.0,
    sun: Sun = Sun(),
    sensor_noise: float = 3.0,
    blur_sigma: float = 0.6,
    rng: np.random.Generator | None = None,
) -> RenderResult:
    """Render the image of a camera at ``camera_position`` (ENU) with a nadir orientation at
    heading ``yaw`` (or ``orientation``: quaternion ``(x, y, z, w)`` / 3x3 optical rotation).

    ``people`` are :class:`Person` objects (positions at ``time``); the ground texture
    is fixed by ``seed``; ``rng`` drives only the sensor noise (default: from ``seed``
    and ``time``). Returns the RGB image and the ground truth of every person.
    """
    cam = np.asarray(camera_position, dtype=float).reshape(3)
    if not np.all(np.isfinite(cam)):
        raise ValueError(f"camera position must be finite, got {cam.tolist()}")
    rotation = _as_rotation(orientation, yaw)
    s = scaled_spec(spec, downscale)
    w, h = s.image_width, s.image_height
    z_ground = float(grid.sample_bilinear(elevation, cam[0], cam[1]))
    # Height range of the terrain the rays can meet: the footprint window of the coverage model.
    rows, cols = footprint_window(grid, elevation, cam, rotation, s, 1e4)
    patch = elevation[max(rows.start - 1, 0): rows.stop + 1, max(cols.start - 1, 0): cols.stop + 1]
    z_bounds = (float(np.nanmin(patch)), float(np.nanmax(patch))) if np.isfinite(patch).any() else None
    ground, okm = ground_points(grid, elevation, cam, rotation, s, z_bounds)
    pixel_m = max(s.gsd_cm(max(cam[2] - z_ground, 0.1))) / 100.0
    gx = np.where(okm, ground[..., 0], 0.0)
    gy = np.where(okm, ground[..., 1], 0.0)
    col, canopy = ground_colour(gx, gy, seed, pixel_m, sun)
    # Sky/no-data pixels: flat haze colour.
    col[~okm] = (200.0, 205.0, 210.0)
    canopy &= okm

    views: list[PersonView] = []
    pos2 = people_positions(people, time) if len(people) else np.zeros((0, 2))
    if len(pos2):
        zs = grid.sample_bilinear(elevation, pos2[:, 0], pos2[:, 1])
        inside = grid.contains(pos2[:, 0], pos2[:, 1])
        pos3 = np.column_stack((pos2, np.where(inside, zs, np.nan)))
        from coverage_tracker.camera_geometry import project_points

        pu, pv, depth = project_points(np.nan_to_num(pos3), cam, rotation, s)
        los = np.zeros(len(pos3), dtype=bool)
        finite = np.isfinite(pos3).all(axis=1)
        if finite.any():
            los[finite] = line_of_sight(grid, elevation, pos3[finite], cam)
        sd = sun.shadow_direction()
        for i, person in enumerate(people):
            rng_m = float(np.linalg.norm(pos3[i] - cam)) if finite[i] else float("nan")
            gsd = max(s.gsd_cm(rng_m)) if np.isfinite(rng_m) else float("nan")
            margin_px = 2.2 * 100.0 / gsd if np.isfinite(gsd) else 0.0
            near = finite[i] and depth[i] > 0 and -margin_px <= pu[i] <= w + margin_px and -margin_px <= pv[i] <= h + margin_px
            fov = bool(near and 0 <= pu[i] <= w and 0 <= pv[i] <= h)
            if not near:
                views.append(PersonView(i, tuple(pos3[i]), fov, bool(los[i]), 0.0, None, gsd))
                continue
            c0, c1 = int(max(pu[i] - margin_px, 0)), int(min(pu[i] + margin_px + 1, w))
            r0, r1 = int(max(pv[i] - margin_px, 0)), int(min(pv[i] + margin_px + 1, h))
            win = (slice(r0, r1), slice(c0, c1))
            px, py = pos2[i]
            dx, dy = gx[win] - px, gy[win] - py
            wok = okm[win] & (np.abs(ground[win][..., 2] - pos3[i, 2]) < 1.0)  # same surface, not a ridge
            # Shadow: the body shape swept away from the sun over its height's shadow length.
            length = _HEIGHTS[person.pose] / math.tan(max(sun.elevation, 0.1))
            along = dx * sd[0] + dy * sd[1]
            across = -dx * sd[1] + dy * sd[0]
            shadow = wok & (along > 0) & (along < length) & (np.abs(across) < 0.2 * (1 - 0.4 * along / max(length, 1e-6)))
            ch, sh = math.cos(person.heading), math.sin(person.heading)
            a = dx * ch + dy * sh
            b = -dx * sh + dy * ch
            torso, legs, head = _body(person.pose, a, b)
            torso &= wok
            legs &= wok
            head &= wok
            body = torso | legs | head
            cwin = col[win]
            cwin[shadow & ~body & ~canopy[win]] *= 0.5
            shade = 0.85 + 0.3 * value_noise(gx[win], gy[win], 0.12, seed + 31 + i)[..., None]
            cwin[torso] = (CLOTHING[person.clothing] * shade)[torso]
            cwin[legs] = (CLOTHING[person.trousers] * shade * 0.85)[legs]
            cwin[head] = (HAIR[person.hair] * shade)[head]
            # Canopy over the person: re-draw the vegetation colour there.
            hidden = body & canopy[win]
            if hidden.any():
                leaf, _ = ground_colour(gx[win][hidden], gy[win][hidden], seed, pixel_m, sun)
                cwin[hidden] = leaf
            col[win] = cwin
            visible = body & ~canopy[win] & bool(los[i])
            n_body = int(body.sum())
            frac = float(visible.sum()) / n_body if n_body else 0.0
            box = None
            if visible.sum() >= MIN_VISIBLE_PIXELS:
                rr, cc = np.nonzero(visible)
                box = (float(c0 + cc.min()), float(r0 + rr.min()), float(c0 + cc.max() + 1), float(r0 + rr.max() + 1))
            views.append(PersonView(i, tuple(pos3[i]), fov, bool(los[i]), frac, box, gsd))

    img = col
    if blur_sigma > 0:
        import cv2

        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if sensor_noise > 0:
        noise_rng = rng if rng is not None else np.random.default_rng([seed & 0xFFFFFFFF, int(time * 1000) & 0xFFFFFFFF])
        noise = noise_rng.standard_normal(img.shape, dtype=np.float32)
        noise *= np.float32(sensor_noise)
        noise += img
        img = noise
    image = np.clip(img, 0, 255, out=img).astype(np.uint8)
    return RenderResult(image, views, s, ground)
