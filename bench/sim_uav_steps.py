"""Lockstep throughput of sim_uav alone: the sim as its own process, a trivial echo
controller (answers every odometry at once) in this one. Prints steps/s, the real-time
factor at dt 0.1 s, and the sim's own work per step (its loop time minus its waits).

    source scripts/env.sh && python bench/sim_uav_steps.py [steps] [uav counts...]
"""
from __future__ import annotations

import re
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context

from sim_uav.echo_peer import EchoPeer, start_sim, stamp_ns, stop

DOMAIN = 49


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


if __name__ == "__main__":
    main()
