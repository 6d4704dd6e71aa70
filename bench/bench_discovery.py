"""How long a new process waits to discover the graph, and what an idle participant costs.

    python bench/bench_discovery.py [--starts 15] [--idle 10]

A publisher process holds one latched (reliable, transient local) sample; ``--starts`` times,
a new subscriber process starts and reports the wall seconds from its node's creation to the
sample (what a node that starts after the others waits, e.g. sim_uav for /terrain/elevation).
Then ``--idle`` seconds of CPU of 10 idle participants side by side. Both with the project's
Fast DDS profile (sar_common/fastdds_profile.xml) and with Fast DDS's defaults (no profile),
alternating start by start, so the two see the same machine. Absolute figures differ between
machines: compare the two columns, and with bench/bench_mpc.py and bench/sim_uav_steps.py.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time

TOPIC = "/bench_discovery"
IDLE_PARTICIPANTS = 10


def _qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def publisher(seconds: float) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("bench_discovery_pub")
    node.create_publisher(String, TOPIC, _qos()).publish(String(data="latched"))
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except ExternalShutdownException:  # terminated by the benchmark
        pass


def subscriber(timeout: float) -> None:
    import rclpy
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("bench_discovery_sub")
    received: list[float] = []
    node.create_subscription(String, TOPIC, lambda _: received.append(time.monotonic()), _qos())
    start = time.monotonic()
    while not received and time.monotonic() - start < timeout:
        rclpy.spin_once(node, timeout_sec=0.01)
    print(f"{received[0] - start:.4f}" if received else "nan", flush=True)


def idle(seconds: float) -> None:
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_discovery_idle")  # held: a collected node leaves the graph
    time.sleep(2.0)  # discovery of the others first
    usage = resource.getrusage(resource.RUSAGE_SELF)
    before = usage.ru_utime + usage.ru_stime
    time.sleep(seconds)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(f"{(usage.ru_utime + usage.ru_stime - before) * 1000.0 / seconds:.3f}", flush=True)
    node.destroy_node()


def _environment(profile: str | None, domain: int) -> dict[str, str]:
    from sar_common.dds_profile import PROFILE_VARIABLES

    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if profile is not None:
        env[PROFILE_VARIABLES[0]] = profile
    return env


def _run(role: str, env: dict[str, str], *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, "--role", role, *args], env=env,
                            stdout=subprocess.PIPE, text=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=15, help="subscriber starts per profile")
    parser.add_argument("--idle", type=float, default=10.0, help="seconds of idle CPU measured")
    parser.add_argument("--role", choices=["publisher", "subscriber", "idle"], help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "publisher":
        publisher(args.seconds)
        return 0
    if args.role == "subscriber":
        subscriber(args.seconds)
        return 0
    if args.role == "idle":
        idle(args.seconds)
        return 0

    from sar_common.dds_profile import PROFILE_FILE

    profiles = {"project profile": str(PROFILE_FILE), "Fast DDS defaults": None}
    envs = {name: _environment(profile, 90 + i) for i, (name, profile) in enumerate(profiles.items())}
    publishers = [_run("publisher", env, "--seconds", "3600") for env in envs.values()]
    delays: dict[str, list[float]] = {name: [] for name in profiles}
    try:
        time.sleep(2.0)
        for _ in range(args.starts):
            for name, env in envs.items():
                out = _run("subscriber", env, "--seconds", "10").communicate()[0].strip()
                delays[name].append(float(out))
    finally:
        for p in publishers:
            p.terminate()
            p.wait()
    idle_cpu: dict[str, list[float]] = {}
    for name, env in envs.items():
        group = [_run("idle", env, "--seconds", str(args.idle)) for _ in range(IDLE_PARTICIPANTS)]
        idle_cpu[name] = [float(p.communicate()[0]) for p in group]

    print(f"a late subscriber's first latched sample, wall s over {args.starts} starts "
          f"(nan: none within 10 s), and CPU of {IDLE_PARTICIPANTS} idle participants:")
    for name in profiles:
        found = [d for d in delays[name] if d == d]
        print(f"  {name:18s} mean {statistics.fmean(found):.3f}  median {statistics.median(found):.3f}  "
              f"max {max(found):.3f}  missed {len(delays[name]) - len(found)}  |  idle CPU "
              f"{statistics.fmean(idle_cpu[name]):.2f} ms per s per participant")
        print("    " + " ".join(f"{d:.3f}" for d in delays[name]))
    base, ours = (statistics.fmean(d for d in delays[n] if d == d) for n in ("Fast DDS defaults", "project profile"))
    print(f"mean wait, Fast DDS defaults / project profile: {base / ours:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
