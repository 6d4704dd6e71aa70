"""The bridge's last line of defence: every outgoing setpoint through the shared guard.

:class:`SetpointGate` owns a :class:`sar_common.safety.SetpointGuard` built from the
mission's search area (flight-area polygon = geofence, ceiling, minimum height above
terrain) and the terrain elevation (map-frame z). Until both are known a setpoint is
not forwarded at all when ``require_limits`` is set: the stream then stops and the
autopilot holds (never fly an aircraft without its fence). Interventions are counted
across rebuilds of the guard (a new search area or terrain revision).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from sar_common.grid import GridSpec
from sar_common.presets import UavLimits
from sar_common.safety import GuardResult, SafetyLimits, SetpointGuard, limits_from_search_area

NO_LIMITS = "no_limits"        # dropped: search area or terrain not received yet


@dataclass(frozen=True)
class GateResult:
    forwarded: bool
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # ENU [m/s]
    yaw_rate: float = 0.0                                               # ENU [rad/s]
    interventions: tuple[str, ...] = ()


class SetpointGate:
    def __init__(self, uav_limits: UavLimits, margin: float, horizon_s: float, require_limits: bool = True) -> None:
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"geofence margin must be >= 0, got {margin}")
        if not (math.isfinite(horizon_s) and horizon_s >= 0):
            raise ValueError(f"guard horizon must be >= 0, got {horizon_s}")
        self.uav_limits = uav_limits
        self.margin = float(margin)
        self.horizon_s = float(horizon_s)
        self.require_limits = require_limits
        self.counts: Counter[str] = Counter()
        self.checked = 0
        self.forwarded = 0
        self._area: tuple[np.ndarray, float, float] | None = None
        self._terrain: tuple[GridSpec, np.ndarray] | None = None
        self._guard: SetpointGuard | None = None

    @property
    def has_area(self) -> bool:
        return self._area is not None

    @property
    def has_terrain(self) -> bool:
        return self._terrain is not None

    @property
    def ready(self) -> bool:
        return self._guard is not None and (not self.require_limits or self.has_terrain)

    @property
    def limits(self) -> SafetyLimits | None:
        """The guard's limits (from the search area), None before it arrived."""
        return None if self._guard is None else self._guard.limits

    @property
    def total_interventions(self) -> int:
        return int(sum(v for k, v in self.counts.items() if k != NO_LIMITS))

    def set_search_area(
        self, flight_area: np.ndarray, max_altitude: float, min_height_above_terrain: float,
        no_fly_zones: tuple[np.ndarray, ...] = (),
    ) -> None:
        """Geofence polygon (N, 2) ENU, ceiling (map z; <= 0 or inf: none), min height [m], no-fly polygons."""
        # the controller's rule (one function); it validates, errors go to the caller
        limits = limits_from_search_area(flight_area, max_altitude, min_height_above_terrain, tuple(no_fly_zones),
                                         self.margin)
        if limits.geofence is None:
            raise ValueError("the search area has no flight area: the bridge flies only inside a geofence")
        guard = SetpointGuard(limits, self.terrain_height, self.uav_limits, horizon_s=self.horizon_s)
        self._area = (limits.geofence, limits.max_altitude, limits.min_height_above_terrain)
        self._guard = guard

    def set_terrain(self, grid: GridSpec, elevation: np.ndarray) -> None:
        """Map-frame terrain z on a grid (NaN: no data)."""
        values = np.asarray(elevation, dtype=float)
        if values.shape != grid.shape:
            raise ValueError(f"terrain shape {values.shape} != grid shape {grid.shape}")
        if not np.isfinite(values).any():
            raise ValueError("terrain has no finite cell")
        self._terrain = (grid, values)

    def terrain_height(self, x, y) -> np.ndarray:
        """Map-frame terrain z at points; NaN outside the grid or without terrain."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        out = np.full(x.shape, np.nan)
        if self._terrain is None:
            return out
        grid, values = self._terrain
        ok = np.isfinite(x) & np.isfinite(y) & grid.contains(x, y)
        if ok.any():
            out[ok] = grid.sample_bilinear(values, x[ok], y[ok])
        return out

    def check(self, position, velocity, yaw_rate: float) -> GateResult:
        """The safe setpoint for ``velocity``/``yaw_rate`` (ENU) at ``position`` (ENU; NaN if
        unknown: the guard then hovers)."""
        self.checked += 1
        if not self.ready:
            self.counts[NO_LIMITS] += 1
            return GateResult(False, interventions=(NO_LIMITS,))
        result: GuardResult = self._guard.check(np.asarray(position, float), np.asarray(velocity, float), yaw_rate)
        self.counts.update(result.interventions)
        self.forwarded += 1
        return GateResult(True, result.velocity, result.yaw_rate, tuple(result.interventions))
