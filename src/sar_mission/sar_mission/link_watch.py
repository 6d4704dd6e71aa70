"""Ground-side view of the radio link: when an aircraft went silent and came back (no rclpy).

The ground station hears each aircraft through its pose. :class:`LinkWatch` is fed the
wall time (and simulated time) of every pose message per UAV and, polled, says when a
UAV has been silent for ``timeout_s`` wall seconds (``link_lost``) and when it is heard
again (``link_restored``, with the gap in wall and simulated seconds). The harness of the
ground role publishes these as ``/mission/events`` (source ``link_watch``), so the recording
and summary.json show every gap.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

DEFAULT_TIMEOUT_S = 3.0  # [wall s] of silence before a UAV's link counts as lost


@dataclass
class _Uav:
    last_wall: float | None = None
    last_sim: float = 0.0
    lost_at_wall: float | None = None
    lost_at_sim: float = 0.0


@dataclass
class LinkWatch:
    uav_ids: list[str]
    timeout_s: float = DEFAULT_TIMEOUT_S
    _uavs: dict[str, _Uav] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.timeout_s > 0.0:
            raise ValueError(f"link watch timeout must be positive, got {self.timeout_s}")
        self._uavs = {u: _Uav() for u in self.uav_ids}

    def heard(self, uav_id: str, wall: float, sim_time: float) -> dict[str, Any] | None:
        """A message of ``uav_id`` arrived; returns the ``link_restored`` event if it ends a gap."""
        uav = self._uavs.get(uav_id)
        if uav is None:
            return None
        event = None
        if uav.lost_at_wall is not None:
            event = {"event": "link_restored", "uav_id": uav_id,
                     "t": sim_time, "lost_t": uav.lost_at_sim,
                     "gap_wall_s": round(wall - uav.last_wall, 3),
                     "gap_sim_s": round(sim_time - uav.lost_at_sim, 3)}
            uav.lost_at_wall = None
        uav.last_wall, uav.last_sim = wall, max(uav.last_sim, sim_time)
        return event

    def poll(self, wall: float) -> list[dict[str, Any]]:
        """``link_lost`` events of the UAVs silent for ``timeout_s`` since they were last heard
        (only UAVs heard at least once: before its first message a UAV is starting, not lost)."""
        events = []
        for uav_id, uav in self._uavs.items():
            if uav.last_wall is None or uav.lost_at_wall is not None:
                continue
            if wall - uav.last_wall >= self.timeout_s:
                uav.lost_at_wall, uav.lost_at_sim = wall, uav.last_sim
                events.append({"event": "link_lost", "uav_id": uav_id, "t": uav.last_sim,
                               "silent_wall_s": round(wall - uav.last_wall, 3)})
        return events

    def lost(self) -> dict[str, float]:
        """UAVs whose link is down now, with the simulated time they were last heard at."""
        return {u: s.lost_at_sim for u, s in self._uavs.items() if s.lost_at_wall is not None}


def stall_reason(sim_time: float, stall_s: float, lost: dict[str, float]) -> str:
    """Why a mission stopped whose simulated time stood still for ``stall_s`` wall seconds;
    ``lost`` (:meth:`LinkWatch.lost`): the aircraft silent since a link loss, whose end the
    ground cannot have heard, say so."""
    stalled = f"simulated time stalled at {sim_time:.1f} s for {stall_s:.0f} s"
    if not lost:
        return f"{stalled} (see logs/)"
    since = ", ".join(f"{u} since t = {t:.1f} s" for u, t in sorted(lost.items()))
    return (f"{stalled}: no link to {since}; the aircraft may have ended its mission while the link was down "
            "(its onboard recording holds the rest)")


def parse_event(text: str | bytes) -> dict[str, Any] | None:
    """One ``/mission/events`` message as its JSON object; None for text that is not one."""
    try:
        event = json.loads(text)
    except (UnicodeDecodeError, ValueError):
        return None
    return event if isinstance(event, dict) else None


def simulator_finished(event: dict[str, Any]) -> tuple[float, list[str]] | None:
    """For sim_uav's ``finished`` event: the simulated time it finished at and the UAVs it flew
    (its ``counters``' keys); None for any other event or one whose fields are malformed."""
    if event.get("source") != "sim_uav" or event.get("event") != "finished":
        return None
    t, counters = event.get("t", 0.0), event.get("counters") or {}
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or not isinstance(counters, dict):
        return None
    return float(t), [str(uav_id) for uav_id in counters]
