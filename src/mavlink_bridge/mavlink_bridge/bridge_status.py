"""What ``mavlink/status`` says (pure: no rclpy): the level and message of the link's
state, and every key/value the bridge reports. Levels are diagnostic_msgs/DiagnosticStatus's
(OK 0, WARN 1, ERROR 2)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

OK, WARN, ERROR = 0, 1, 2


@dataclass
class BridgeFacts:
    """The node's share of the status: the map anchor, the guard, the checks, its counters."""

    anchor_source: str
    gate: Any                      # mavlink_bridge.setpoint_gate.SetpointGate
    signing: bool
    prearm_reasons: list[str]
    fence_state: str
    gcs_url: str
    counts: dict[str, int] = field(default_factory=dict)


def summary(s: Any, t: Any, facts: BridgeFacts) -> tuple[int, str]:
    """Level and message of session ``s`` (its telemetry ``t``), the worst state first."""
    stale = s.link_up and s.position_stale
    if not s.link_up:
        return ERROR, "no heartbeat from the autopilot"
    if s.control_error:
        return ERROR, s.control_error
    if stale:
        # heartbeat fine, position frozen: flying blind (ERROR) or not yet flying (WARN)
        return (ERROR if s.want_control else WARN,
                f"position telemetry stale ({s.position_age():.1f} s) while the heartbeat continues")
    if s.engage_note:
        return WARN, f"entering offboard: {s.engage_note}"
    if s.suspended_reason:
        return WARN, f"not in control: {s.suspended_reason}"
    if not facts.gate.ready:
        return WARN, "waiting for the search area and terrain"
    if s.in_offboard and s.want_control:
        return OK, "in control (offboard)"
    if facts.prearm_reasons and not t.armed:
        return WARN, "pre-arm checks fail: " + "; ".join(facts.prearm_reasons)
    return OK, f"link up, mode {t.mode.value}"


def report(s: Any, facts: BridgeFacts, no_limits_key: str) -> tuple[int, str, str, dict[str, str]]:
    """The whole status of session ``s``: level, message, hardware id and key/values
    (:func:`summary`, :func:`values`), of one reading of its telemetry."""
    t = s.telemetry()
    level, message = summary(s, t, facts)
    return level, message, f"mavlink:{t.system_id}/{t.component_id}", values(s, t, facts, no_limits_key)


def values(s: Any, t: Any, facts: BridgeFacts, no_limits_key: str) -> dict[str, str]:
    """Every key/value of the status (the guard's counters but ``no_limits_key``)."""
    ts = s.timesync
    gate = facts.gate
    out = {
        "link": "up" if s.link_up else "down",
        "dialect": s.dialect.value if s.dialect else "unknown",
        "armed": str(t.armed).lower(),
        "mode": t.mode.value,
        "custom_mode": str(t.custom_mode),
        "in_control": str(s.want_control and s.in_offboard).lower(),
        "streaming": str(s.streaming).lower(),
        "suspended_reason": s.suspended_reason,
        "heartbeat_age": f"{s.heartbeat_age():.3f}",
        "anchor_source": facts.anchor_source or "none",
        "limits_ready": str(gate.ready).lower(),
        "guard_interventions": str(gate.total_interventions),
        "signing": "on" if facts.signing else "off",
        "control_error": s.control_error,
        "prearm": "; ".join(facts.prearm_reasons) if facts.prearm_reasons else "ok",
        "home_known": str(s.home_known).lower(),
        "autopilot_fence": facts.fence_state,
        "position_stale": str(bool(s.link_up and s.position_stale)).lower(),
        "position_age": f"{s.position_age():.3f}",
        "timesync_rtt_ms": "" if ts.rtt_ms is None else f"{ts.rtt_ms:.2f}",
        "timesync_offset_s": "" if ts.offset_s is None else f"{ts.offset_s:.6f}",
        "gcs": facts.gcs_url or "none",
    }
    sig = s.signing_counters()  # pymavlink's own: badsig = packets whose signature failed
    out.update({"goodsig": str(sig["goodsig"]), "badsig": str(sig["badsig"]), "signing_rejected": str(sig["rejected"])})
    out.update({k: str(v) for k, v in facts.counts.items()})
    out.update({f"guard_{k}": str(v) for k, v in sorted(gate.counts.items()) if k != no_limits_key})
    out.update({k: str(v) for k, v in s.stats.items()})
    return out


def startup_text(bridge: Any, session: Any) -> str:
    """The node's first log line: link, dialect, signing, setpoint rate, recovery, auto engage
    (of its :class:`~mavlink_bridge.node_config.BridgeConfig` and ``SessionConfig``)."""
    return (f"{bridge.uav_id}: MAVLink {bridge.connection_url} (dialect {session.dialect}, signing "
            f"{'on' if session.signing_key else 'off'}), setpoints {session.setpoint_rate} Hz, "
            f"recovery '{session.recovery_policy}', auto_engage {bridge.auto_engage}")


def area_text(anchor: Any, vertices: int, max_altitude: float, min_height: float) -> str:
    """The log line of ``map`` anchored at a (new) search area: its ``anchor`` (a
    GeoAnchor), the flight area's vertex count, its ceiling and minimum height [m]."""
    return (f"map anchored at the search area ({anchor.latitude:.7f}, {anchor.longitude:.7f}, "
            f"{anchor.altitude:.2f} m); geofence {vertices} vertices, ceiling {max_altitude} m, h_min {min_height} m")


class StatusTriggers:
    """When ``mavlink/status`` goes out between its periods: on a session warning or error,
    a mode change or a link coming back, and on a heartbeat with a new armed state or mode."""

    def __init__(self) -> None:
        self._armed_mode: tuple[Any, Any] | None = None

    @staticmethod
    def on_event(level: str, text: str) -> bool:
        """Whether the session's event (level error | warn | info, text) is worth a status."""
        return level != "info" or "mode" in text or "back" in text

    def on_heartbeat(self, armed: bool, mode: Any) -> bool:
        """Whether a heartbeat's armed state and mode differ from the last one's."""
        changed = (armed, mode) != self._armed_mode
        self._armed_mode = (armed, mode)
        return changed
