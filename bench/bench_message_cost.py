"""CPU per message of rclpy over Fast DDS on this machine: what each delivery in the graph costs.

    python bench/bench_message_cost.py [--rate 200] [--seconds 6]

One publisher process sends rosgraph_msgs/Clock and nav_msgs/Odometry at ``--rate`` Hz;
subscriber processes (each its own node and EventsExecutor, spun as sar_common.ros.node_main
spins) take them as rclpy message objects, or raw and decoded by sar_common.cdr (what the
graph's odometry readers do). Each process reports its CPU seconds (all threads, DDS
included) per message from the first message on.

A lockstep step of the default mission publishes 3 messages (clock, odometry, setpoint)
and delivers them 5 times (the clock to the recorder; the odometry to the controller and
the recorder; the setpoint to the simulator and the recorder), and every fifth step the
pose (to the planner, the coverage node, the viz node, the harness's monitor and the
recorder) and tf (to the recorder), sim_uav's pose_period being 0.5 s: with the per-message figures
printed here, that is the graph's messaging cost per simulated step, beside the nodes' own
work (bench/bench_core_loop.py). Absolute figures differ between machines: compare them
side by side, and with bench/bench_mpc.py and bench/sim_uav_steps.py.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

TOPICS = {"clock": "/bench_clock", "odometry": "/bench_odom"}


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def publisher(rate: float, seconds: float) -> None:
    import rclpy
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    clock_pub = node.create_publisher(Clock, TOPICS["clock"], 10)
    odom_pub = node.create_publisher(Odometry, TOPICS["odometry"], 10)
    deadline = time.monotonic() + 30.0
    while clock_pub.get_subscription_count() < 1 or odom_pub.get_subscription_count() < 1:  # one reader each
        if time.monotonic() > deadline:
            raise SystemExit("bench_message_cost: the readers did not match within 30 s")
        time.sleep(0.05)
    time.sleep(1.0)
    odometry, clock = Odometry(), Clock()
    odometry.header.frame_id, odometry.child_frame_id = "map", "uav0/base_link"
    sent, start, cpu0 = 0, time.monotonic(), _cpu()
    while time.monotonic() - start < seconds:
        clock.clock.sec = odometry.header.stamp.sec = sent
        odometry.pose.pose.position.x = float(sent)
        clock_pub.publish(clock)
        odom_pub.publish(odometry)
        sent += 1
        time.sleep(max(0.0, start + sent / rate - time.monotonic()))
    print(f"{'publish':<40} {1e6 * (_cpu() - cpu0) / (2 * sent):8.0f} us CPU per message ({2 * sent} sent)", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def subscriber(kind: str, raw: bool, seconds: float) -> None:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock

    from sar_common.cdr import decode_odometry

    rclpy.init()
    node = rclpy.create_node(f"bench_{kind}_{'raw' if raw else 'object'}")
    state = {"n": 0, "cpu0": 0.0, "last": time.monotonic()}

    def on_message(msg) -> None:
        if raw:
            decode_odometry(msg)
        if state["n"] == 0:
            state["cpu0"] = _cpu()
        state["n"] += 1
        state["last"] = time.monotonic()

    msg_type = Clock if kind == "clock" else Odometry
    node.create_subscription(msg_type, TOPICS[kind], on_message, 10, raw=raw)
    executor = EventsExecutor()
    executor.add_node(node)
    give_up = time.monotonic() + seconds + 40.0
    while time.monotonic() < give_up and not (state["n"] and time.monotonic() - state["last"] > 1.0):
        executor.spin_once(timeout_sec=0.1)
    received = state["n"] - 1  # CPU counted from the first message on
    label = f"receive {kind}{' (raw, sar_common.cdr)' if raw else ' (rclpy object)'}"
    print(f"{label:<40} {1e6 * (_cpu() - state['cpu0']) / max(received, 1):8.0f} us CPU per message "
          f"({received + 1} received)", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=200.0, help="messages per second per topic")
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--role", choices=["publisher", "clock", "odometry", "odometry_raw"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "publisher":
        publisher(args.rate, args.seconds)
        return
    if args.role:
        subscriber(args.role.split("_")[0], args.role.endswith("_raw"), args.seconds)
        return
    from sar_mission.harness import random_domain_id

    env = dict(os.environ, ROS_DOMAIN_ID=str(random_domain_id()))
    here = [sys.executable, __file__, "--rate", str(args.rate), "--seconds", str(args.seconds)]
    print(f"rclpy over {env.get('RMW_IMPLEMENTATION', 'the default rmw')}, {args.rate:g} Hz per topic for "
          f"{args.seconds:g} s, domain {env['ROS_DOMAIN_ID']}", flush=True)
    for readers in (["clock", "odometry"], ["odometry_raw", "clock"]):
        procs = [subprocess.Popen(here + ["--role", role], env=env) for role in readers]
        publisher_proc = subprocess.Popen(here + ["--role", "publisher"], env=env)
        for proc in [publisher_proc, *procs]:
            proc.wait(timeout=args.seconds + 90.0)


if __name__ == "__main__":
    main()
