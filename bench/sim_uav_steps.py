"""Lockstep throughput of sim_uav alone: the sim as its own process, a trivial echo
controller (answers every odometry at once) in this one. Prints steps/s, the real-time
factor at dt 0.1 s, and the sim's own work per step (its loop time minus its waits); then
the simulated world's share of it: :class:`sim_uav.world.SimWorld` alone in this process
(setpoints, step, odometry positions; no DDS), on the echo peer's terrain.

    source scripts/env.sh && python bench/sim_uav_steps.py [steps] [uav counts...]
"""
from __future__ import annotations

import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from ament_index_python.packages import get_package_share_directory
from rclpy.context import Context

from sar_common.grid import GridSpec
from sar_mission.harness import random_domain_id
from sim_uav.echo_peer import EchoPeer, start_sim, stamp_ns, stop
from sim_uav.world import SimWorld

DOMAIN = random_domain_id()  # not a fixed one: two benchmarks at once would cross-talk


def run(n_uavs: int, steps: int, work: Path) -> tuple[float, str]:
    ids = [f"uav{i}" for i in range(n_uavs)]
    params = {"uav_ids": ids, "dt": 0.1, "max_sim_time": steps * 0.1, "wait_for_coverage_ack": False,
              "start_height": 40.0}
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    log = work / f"sim_{n_uavs}.log"
    proc = start_sim(params, DOMAIN, log)
    peer = EchoPeer(ids, context=ctx, command=lambda u, k, o: (5.0, 1.0, 0.0, 0.1))
    marks = {}

    def watch() -> bool:
        odom = peer.odom[ids[0]]
        if odom and "start" not in marks and stamp_ns(odom[-1].header.stamp) >= 100 * 10**8:
            marks["start"] = (time.perf_counter(), len(odom))
        return proc.poll() is not None

    try:
        peer.spin_until(watch, 120.0)
        end = time.perf_counter()
    finally:
        stop(proc)
        peer.close()
        rclpy.shutdown(context=ctx)
    t0, n0 = marks["start"]
    rate = (len(peer.odom[ids[0]]) - n0) / (end - t0)
    return rate, log.read_text()


def world_us_per_step(n_uavs: int, steps: int) -> float:
    """Wall us per step of the world alone, with the bench's parameters and setpoints."""
    config = Path(get_package_share_directory("sim_uav")) / "config" / "sim_uav.yaml"
    params = yaml.safe_load(config.read_text())["sim_uav"]["ros__parameters"]
    params.update(uav_ids=[f"uav{i}" for i in range(n_uavs)], start_height=40.0)
    world = SimWorld.from_parameters(params)
    grid = GridSpec(-500.0, -500.0, 10.0, 100, 100)  # EchoPeer's flat ground, as the sim receives it
    world.set_terrain(grid, np.full(grid.shape, 100.0, np.float32))
    world.start()
    position = world.odometry_position
    start = time.perf_counter()
    for _ in range(steps):
        for v in world.vehicles:
            position(v.state)
            world.accept_setpoint(v, world.now_ns, 5.0, 1.0, 0.0, 0.1)
        world.advance()
    return 1e6 * (time.perf_counter() - start) / steps


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    counts = [int(a) for a in sys.argv[2:]] or [1, 2, 4]
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            rate, text = run(n, steps, Path(tmp))
            own = re.search(r"\(([0-9]+) steps/s, sim's own work ([0-9]+) us/step, process CPU ([0-9]+) us/step\)",
                            text)
            sim_rate, busy, cpu = own.groups() if own else ("?", "?", "?")
            print(f"{n} UAV(s): {rate:.0f} steps/s seen by the controller (x{rate * 0.1:.0f} real time at dt 0.1 s); "
                  f"sim's loop {sim_rate} steps/s, its own work {busy} us/step wall, {cpu} us/step CPU "
                  f"(sim process, DDS threads included)")
        for n in counts:
            print(f"{n} UAV(s): the world alone {world_us_per_step(n, steps):.1f} us/step (SimWorld, no DDS)")


if __name__ == "__main__":
    main()
