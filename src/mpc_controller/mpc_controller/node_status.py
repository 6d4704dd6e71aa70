"""What ``controller/status`` says (no rclpy here): level, message and key/values of a
step's command. Levels are diagnostic_msgs/DiagnosticStatus's (OK 0, WARN 1, ERROR 2)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sar_common.safety import INTERVENTIONS, MIN_HEIGHT

from mpc_controller.controller import TAKE_OFF, Command

OK, WARN, ERROR = 0, 1, 2


@dataclass
class StepCounters:
    """The node's own counts (the controller's are its ``stats``)."""

    steps: int = 0
    nan_odometry: int = 0
    undecodable_odometry: int = 0  # bytes that were no Odometry (ignored: there is no stamp to answer)
    ignored_routes: int = 0  # routes refused (no Path, or no poses): the last good one stays
    errors: int = 0
    step_time: float = 0.0  # [s] wall time in controller steps (for the cost breakdown)


def level_and_message(command: Command) -> tuple[int, str]:
    """WARN for a fallback or a guard intervention, ERROR for a hover; OK for the take-off's
    climb, whose guard keeps the vehicle climbing to the minimum height it starts below."""
    if command.mode == "hover":
        return ERROR, "hover (no usable odometry or a failed step)"
    if command.mode == TAKE_OFF and (command.guard is None or set(command.guard.interventions) <= {MIN_HEIGHT}):
        return OK, "take_off (climbing to the minimum height above the terrain)"
    if command.mode == "fallback" or (command.guard is not None and command.guard.intervened):
        return WARN, command.mode
    return OK, command.mode


def status_values(stamp_s: float, command: Command, controller: Any, counters: StepCounters,
                  area_received: bool, link: Any) -> list[tuple[str, str]]:
    """The key/values of ``controller`` (its stats and guard) after ``command`` at ``stamp_s``;
    ``link`` is the node's :class:`mpc_controller.link_loss.LinkLossPolicy`."""
    stats, guard = controller.stats, controller.guard
    values = [
        ("stamp", f"{stamp_s:.3f}"),
        ("mode", command.mode),
        ("steps", str(counters.steps)),
        ("solves", str(stats.solves)),
        ("fallbacks", str(stats.fallbacks)),
        ("take_off_steps", str(stats.take_off_steps)),
        ("take_off_interventions", str(stats.take_off_interventions)),
        ("hovers", str(stats.hovers)),
        ("nan_odometry", str(counters.nan_odometry)),
        ("undecodable_odometry", str(counters.undecodable_odometry)),
        ("ignored_routes", str(counters.ignored_routes)),
        ("step_errors", str(counters.errors)),
        ("solver_status", stats.last_status),
        ("solve_time_ms", f"{1e3 * stats.last_solve_time:.3f}" if math.isfinite(stats.last_solve_time) else "nan"),
        ("max_solve_time_ms", f"{1e3 * stats.max_solve_time:.3f}"),
        *((key, f"{value:.3f}") for key, value in stats.solve_time_summary().items()),
        ("step_time_mean_ms", f"{1e3 * counters.step_time / max(counters.steps, 1):.3f}"),
        ("replans", ",".join(f"{why}:{n}" for why, n in sorted(stats.replans.items()))),
        ("guard_interventions", str(guard.total_interventions if guard is not None else 0)),
        ("guard_checks", str(guard.checks if guard is not None else 0)),
        ("interventions_now", ",".join(command.guard.interventions) if command.guard is not None else ""),
        ("height_above_terrain", f"{command.height_above_terrain:.2f}"),
        ("min_height_above_terrain", f"{controller.min_height:.2f}"),
        ("search_area", "yes" if area_received else "no"),
        ("link_phase", link.phase),
        ("link_losses", str(link.losses)),
    ]
    if guard is not None:
        values += [(f"guard_{name}", str(guard.counts.get(name, 0))) for name in INTERVENTIONS]
    return values
