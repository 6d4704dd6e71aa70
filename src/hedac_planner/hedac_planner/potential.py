"""One HEDAC planning epoch without ROS: the potential u from the undetected density m,
and per UAV the reference heading and the route of the turning law.

:class:`HedacPotential` keeps what outlives an epoch: the resampler onto the planning grid,
the search-area mask and the solver, which is rebuilt only when the planning grid or the
domain changes. The planner node (:mod:`hedac_planner.hedac_planner_node`) and the
in-process core loop (:mod:`sar_mission.core_loop`) both plan with it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from hedac_planner.hedac import HedacSolver, Resampler
from hedac_planner.route import predict_route
from sar_common.grid import GridSpec
from sar_common.presets import UavLimits


@dataclass(frozen=True)
class Reference:
    """What the planner publishes for one UAV at an epoch."""

    heading: float                  # [rad] direction of grad u at the UAV (its yaw where grad u vanishes)
    gradient: tuple[float, float]   # grad u at the UAV, (0, 0) where it vanishes
    route: np.ndarray               # (N, 3) x, y, heading (hedac_planner.route.predict_route)


class HedacPotential:
    """u on the planning grid and the turning-law references it gives (see module doc)."""

    def __init__(self, alpha: float, beta: float, planning_resolution: float, solver_method: str = "auto") -> None:
        self.alpha = alpha
        self.beta = beta
        self.planning_resolution = planning_resolution
        self.solver_method = solver_method
        self.area: BaseGeometry | None = None  # flight area minus no-fly zones
        self.solver: HedacSolver | None = None
        self.u: np.ndarray | None = None
        self._resampler: Resampler | None = None
        self._area_mask: tuple[GridSpec, np.ndarray] | None = None
        self._interior: tuple[GridSpec, np.ndarray] | None = None  # cells wholly inside the area

    def set_area(self, area: BaseGeometry | None) -> None:
        self.area = area
        if area is not None:
            shapely.prepare(area)  # routes test their points one by one
        self._area_mask = self._interior = None

    def planning_density(self, grid: GridSpec, m: np.ndarray) -> tuple[GridSpec, np.ndarray]:
        """m on the planning grid (NaN outside the domain)."""
        if abs(grid.resolution - self.planning_resolution) <= 1e-9 * self.planning_resolution:
            return grid, m.astype(np.float64)
        if self._resampler is None or self._resampler.source != grid:
            self._resampler = Resampler(grid, grid.resampled(self.planning_resolution))
        return self._resampler.target, self._resampler(m)

    def domain_mask(self, grid: GridSpec, m: np.ndarray) -> np.ndarray:
        """Planning cells where m is finite and, with an area, whose centre lies in it."""
        mask = np.isfinite(m)
        if self.area is not None:
            if self._area_mask is None or self._area_mask[0] != grid:
                x, y = grid.meshgrid()
                self._area_mask = (grid, shapely.contains_xy(self.area, x, y))
            mask &= self._area_mask[1]
        return mask

    def update(self, grid: GridSpec, m: np.ndarray) -> bool:
        """u from the density ``m`` on ``grid``; True when the solver had to be (re)built."""
        grid, m = self.planning_density(grid, m)
        mask = self.domain_mask(grid, m)
        solver = self.solver
        rebuilt = solver is None or solver.grid != grid or not np.array_equal(solver.mask, mask)
        if rebuilt:
            self.solver = solver = HedacSolver(grid, self.alpha, self.beta, mask, method=self.solver_method)
        self.u = solver.solve(m)
        return rebuilt

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Points in a domain cell of the solver and in the area: where routes may go."""
        if isinstance(x, float) and isinstance(y, float):  # one point (the route's steps)
            cell = self.solver.cell_of_point(x, y)
            if cell is None or not self.solver.mask.item(cell):
                return False
            # A cell wholly inside the area answers for every point in it; only the cells
            # the area's boundary crosses ask shapely (most of a route's points are not there).
            if self.area is None or self._interior_cells().item(cell):
                return True
            return bool(shapely.contains_xy(self.area, x, y))
        inside = self.solver.inside(x, y)
        if self.area is None:
            return inside
        return inside & shapely.contains_xy(self.area, x, y)

    def _interior_cells(self) -> np.ndarray:
        """Per solver cell: whether the whole closed cell lies inside the area (its centre
        is inside and farther than half the cell's diagonal from the area's boundary)."""
        grid = self.solver.grid
        if self._interior is None or self._interior[0] != grid:
            x, y = grid.meshgrid()
            margin = 0.5 * math.sqrt(2.0) * grid.resolution * (1.0 + 1e-9)
            boundary = self.area.boundary
            shapely.prepare(boundary)
            interior = shapely.contains_xy(self.area, x, y) & (shapely.distance(boundary, shapely.points(x, y)) > margin)
            self._interior = (grid, interior)
        return self._interior[1]

    def references(self, states: dict[str, tuple[float, float, float]], limits: dict[str, UavLimits],
                   route_step: float, route_steps: int) -> dict[str, Reference]:
        """Per UAV (x, y, yaw at the epoch): heading and route at its full speed and yaw rate."""
        if self.solver is None or self.u is None:
            raise RuntimeError("HedacPotential.references() before the first update()")
        solver, u = self.solver, self.u
        gradient = solver.gradient_function(u)
        # Below this the gradient is round-off: keep the heading.
        min_gradient = 1e-12 * float(np.nanmax(np.abs(u))) / solver.grid.resolution
        out = {}
        for uav_id, (x, y, yaw) in states.items():
            lim = limits[uav_id]
            gx, gy = gradient(x, y)
            finite = math.isfinite(gx) and math.isfinite(gy) and math.hypot(gx, gy) > min_gradient
            route = predict_route(
                gradient, x, y, yaw, lim.horizontal_speed_max, lim.yaw_rate_max, route_step, route_steps,
                self.inside, min_gradient=min_gradient,
            )
            out[uav_id] = Reference(math.atan2(gy, gx) if finite else yaw, (gx, gy) if finite else (0.0, 0.0), route)
        return out
