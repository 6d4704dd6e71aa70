"""Planning epochs of the lockstep protocol (docs/ARCHITECTURE.md), shared by both planners.

The simulator publishes every UAV's odometry at each step ``t_k`` and its pose at the
multiples of ``pose_period``. A planner replans at epoch boundaries only (``t`` a multiple
of ``planning_period``, itself a multiple of ``pose_period``, to within ``tolerance``), once
the pose stamped ``t`` has arrived from *all* UAVs; controllers answer the odometry at ``t``
only when they hold a route of an epoch covering ``t``.

Free running (``lockstep: false``, e.g. a real aircraft behind the MAVLink bridge, on wall
time): :class:`FreeRunningEpochs` makes an epoch on every planning timer tick, from the
latest state of every UAV, whatever its stamp.
"""
from __future__ import annotations

import math
from typing import Generic, TypeVar

State = TypeVar("State")


class _PlannedEpochs:
    """Which complete epoch is still to be planned: shared by both kinds of epoch source."""

    last_complete: int | None = None
    last_planned: int | None = None

    def unplanned(self) -> int | None:
        """The latest complete epoch not planned yet (e.g. waiting for the first density)."""
        if self.last_complete is None or self.last_complete == self.last_planned:
            return None
        return self.last_complete

    def mark_planned(self, k: int) -> None:
        self.last_planned = k


class EpochGate(_PlannedEpochs, Generic[State]):
    """Collects per-UAV states at epoch boundaries and says when an epoch is complete."""

    def __init__(self, uav_ids: list[str], period: float, tolerance: float = 1e-6) -> None:
        if not uav_ids:
            raise ValueError("epoch gate: need at least one UAV id")
        if len(set(uav_ids)) != len(uav_ids):
            raise ValueError(f"epoch gate: duplicate UAV ids in {uav_ids}")
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"epoch gate: planning period must be finite and > 0, got {period}")
        self.uav_ids = list(uav_ids)
        self.period = float(period)
        self.tolerance = float(tolerance)
        self._pending: dict[int, dict[str, State]] = {}
        self.last_complete: int | None = None  # latest epoch with all states
        self.last_planned: int | None = None
        self.states: dict[str, State] = {}  # the states of the latest complete epoch

    def epoch_of(self, t: float) -> int | None:
        """Epoch index of a boundary time, None if ``t`` is not on a boundary."""
        k = round(t / self.period)
        return int(k) if abs(t - k * self.period) <= self.tolerance else None

    def time_of(self, k: int) -> float:
        return k * self.period

    def offer(self, uav_id: str, t: float, state: State) -> int | None:
        """Record a UAV's state at time t; the epoch index if that completed an epoch.

        Returns each epoch at most once. Time going back (a restarted simulation)
        clears what was collected.
        """
        if uav_id not in self.uav_ids:
            return None
        k = self.epoch_of(t)
        if k is None:
            return None
        if self.last_complete is not None and k < self.last_complete:
            self.reset()
        if self.last_complete is not None and k == self.last_complete:
            self.states[uav_id] = state  # a repeated message of the completed epoch
            return None
        bucket = self._pending.setdefault(k, {})
        bucket[uav_id] = state
        if len(bucket) < len(self.uav_ids):
            return None
        self.states = bucket
        self.last_complete = k
        # Older incomplete epochs can never complete usefully now.
        self._pending = {e: b for e, b in self._pending.items() if e > k}
        return k

    def missed_boundary(self, uav_id: str, t: float) -> float | None:
        """The boundary of the next epoch if ``uav_id``'s state at ``t`` is past it and that
        epoch has none of this UAV's: a UAV's states come in time order, so that one will
        never come (states not at the boundaries, or the first ones missed); else None."""
        k = 0 if self.last_complete is None else self.last_complete + 1
        boundary = self.time_of(k)
        if t > boundary + self.tolerance and uav_id in self.uav_ids and uav_id not in self._pending.get(k, {}):
            return boundary
        return None

    def reset(self) -> None:
        self._pending.clear()
        self.states = {}
        self.last_complete = None
        self.last_planned = None


class FreeRunningEpochs(_PlannedEpochs, Generic[State]):
    """Epochs made by a timer from the latest state of each UAV (no lockstep).

    Same interface as :class:`EpochGate` for the planner: :meth:`offer` keeps the latest
    state per UAV (never completes an epoch by itself); :meth:`tick` at time ``t`` makes
    the next epoch once every UAV has a state; :meth:`time_of` is the tick time.
    """

    def __init__(self, uav_ids: list[str], period: float) -> None:
        if not uav_ids:
            raise ValueError("free-running epochs: need at least one UAV id")
        if len(set(uav_ids)) != len(uav_ids):
            raise ValueError(f"free-running epochs: duplicate UAV ids in {uav_ids}")
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"free-running epochs: planning period must be finite and > 0, got {period}")
        self.uav_ids = list(uav_ids)
        self.period = float(period)
        self._latest: dict[str, State] = {}
        self._times: dict[int, float] = {}
        self.last_complete: int | None = None
        self.last_planned: int | None = None
        self.states: dict[str, State] = {}

    def offer(self, uav_id: str, t: float, state: State) -> int | None:
        if uav_id in self.uav_ids:
            self._latest[uav_id] = state
        return None

    def tick(self, t: float) -> int | None:
        """A new epoch at time ``t`` from the latest states; None while a UAV has none."""
        if not math.isfinite(t) or len(self._latest) < len(self.uav_ids):
            return None
        k = 0 if self.last_complete is None else self.last_complete + 1
        self.states = dict(self._latest)
        self._times = {k: float(t)}  # only the latest epoch is ever planned
        self.last_complete = k
        return k

    def time_of(self, k: int) -> float:
        return self._times.get(k, k * self.period)

    def reset(self) -> None:
        self._latest.clear()
        self._times.clear()
        self.states = {}
        self.last_complete = None
        self.last_planned = None

