"""sim_uav's run (no rclpy here): the startup, then step after step until ``max_sim_time``.

:class:`SimRun` orders what a run does (docs/ARCHITECTURE.md, "Simulated time and
lockstep"): wait for the terrain, start the vehicles, wait for the people's zones and the
peers; then each step waits for the setpoints (lockstep) or keeps the pace (free-running),
advances the world, publishes the captures (with ``wait_for_detections``, each image once
its UAV's detector answered the last), waits for their acknowledgements and publishes
the new state, timing each phase (:class:`sim_uav.loop.PhaseTimes`). The waits are
:class:`sim_uav.lockstep_waits.LockstepWaits`; what goes out on topics is the node's
(:class:`Outputs`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

from sar_common import names
from sim_uav.lockstep_waits import LockstepWaits
from sim_uav.loop import LoopConfig, Pace, PhaseTimes, RunStats, start_line
from sim_uav.world import NS, Capture, SimVehicle

# After the controllers matched, let discovery finish in the other direction too
# (their setpoint writers matching our readers) so the first setpoint is not lost.
DISCOVERY_SETTLE = 0.5   # [wall s]
# Every this many steps, /mission/events gets the loop's mean wall time per phase ("phases").
PHASE_EVENT_STEPS = 500
# Free-running, at the end: wall seconds for reliable data to reach the subscribers before exiting.
FREE_RUN_FLUSH_S = 0.2


@dataclass(frozen=True)
class Outputs:
    """What the run publishes, through the node's publishers."""

    state: Callable[[], None]                                  # clock, odometry, pose, /tf at the current time
    captures: Callable[[list[Capture]], list[SimVehicle]]      # a step's captures; the vehicles that took one
    ground_truth: Callable[[], None]                           # the people at the current time
    static_tf: Callable[[], None]


class SimRun:
    """One run of the simulator over ``waits``' world, waiter, logger and event sink."""

    def __init__(self, waits: LockstepWaits, config: LoopConfig, outputs: Outputs) -> None:
        self.waits, self.config, self.out = waits, config, outputs
        self.world, self.log = waits.world, waits.log
        self.phases = PhaseTimes()

    def phase_means(self) -> dict[str, float]:
        """Mean wall seconds per step in each phase of the loop so far (:class:`PhaseTimes`)."""
        return self.phases.means(self.world.step_count)

    def startup(self, missing_peers: Callable[[], list[str]]) -> None:
        """The terrain (for ever), with images the people's zones (bounded), then a chance for
        the controllers, the coverage node and any recorder to be discovered, so that
        neither step 0 nor the first capture is lost."""
        log, timeout, waits, world = self.log, self.config.startup_timeout, self.waits, self.world
        waits.wait_for_terrain()
        for uav in world.start():
            log.error(f"{uav}: no terrain height at the start point; using z = 0")
        for v in world.vehicles:
            log.info(start_line(v))
        self.out.static_tf()
        if self.config.publish_images and waits.spin_while(lambda: not world.people_placed, timeout):
            log.warning(f"no usable {names.SEARCH_AREA} within {timeout} s: images show no people until it arrives")
        if world.people_placed:
            self.out.ground_truth()
        missing = waits.wait_for_peers(missing_peers, timeout, DISCOVERY_SETTLE)
        if missing:
            log.warning(f"starting without {', '.join(missing)}: not discovered within {timeout} s")

    def run(self) -> None:
        """Step until ``max_sim_time`` (or forever; a wait raises to end it), after :meth:`startup`."""
        world, waits, out, config = self.world, self.waits, self.out, self.config
        lockstep, max_ns, wait_ack = world.config.lockstep, config.max_ns, config.wait_for_coverage_ack
        waits.event("started", uav_ids=[v.uav_id for v in world.vehicles], dt=world.dt_ns / NS, lockstep=lockstep)
        out.state()
        stats = RunStats(time.monotonic(), waits.waiter.blocked_time, time.process_time())
        pace = Pace(config.real_time_factor)
        clock = time.perf_counter
        while True:
            # the last state's setpoints are awaited too: they confirm it was delivered
            if lockstep:  # a ceiling on the pace; outside the phases (the controllers answer meanwhile)
                waits.pace(pace)
            t0 = clock()
            if lockstep:
                waits.wait_for_setpoints()
            else:
                waits.pace_free(pace)
            t1 = clock()
            if max_ns and world.now_ns >= max_ns:
                self.phases.add(t1 - t0, 0.0, 0.0)
                break
            waits.pace_without_ground()
            detection_wait = waits.detection_wait_s
            due = out.captures(world.advance())
            if world.ground_truth_due():
                out.ground_truth()
            t2 = clock()
            if due and wait_ack:
                waits.wait_for_acks(due)
            t3 = clock()
            out.state()
            detection_wait = waits.detection_wait_s - detection_wait
            self.phases.add(t1 - t0, clock() - t3 + t2 - t1 - detection_wait, t3 - t2, detection_wait)
            if world.step_count % PHASE_EVENT_STEPS == 0:
                waits.event("phases", steps=world.step_count, wall_s_per_step=self.phase_means())
            line = stats.progress(time.monotonic(), world.now_ns, world.dt_ns, world.step_count, world.counters)
            if line is not None:
                self.log.info(line)
        if config.publish_images and config.wait_for_detections:
            for v in world.vehicles:  # the last images' answers, before the end
                waits.wait_for_detection(v)
        if config.ground_link_timeout > 0.0 and wait_ack:  # a ground on another host: hand it the held captures
            waits.wait_for_ground_at_end(config.ground_link_end_wait)
        if not lockstep:
            waits.spin_until(time.monotonic() + FREE_RUN_FLUSH_S)
        self.log.info(stats.summary(time.monotonic(), waits.waiter.blocked_time, time.process_time(),
                                    world.step_count, world.counters()))
        waits.event("finished", steps=world.step_count, counters=world.counters())
