#!/usr/bin/env python3
"""Round-trip latency of the MAVLink path: a ROS setpoint through mavlink_bridge and the
MAVLink vehicle simulator back to the ROS odometry, median and p95.

Three processes (this one, the bridge, the simulator), loopback UDP and DDS. The vehicle
hovers in OFFBOARD; the bench publishes velocity steps (+v / -v east, alternating) and
times each from publish to the first ``odom`` whose velocity has moved towards the new
setpoint by more than ``THRESHOLD`` (two quanta of GLOBAL_POSITION_INT's cm/s). Its
floor is set by the simulator: one or two physics steps (the acceleration limits move the
velocity by 0.02 to 0.036 m/s per 10 ms step) plus up to one telemetry period. The same steps are then timed without ROS, through an AutopilotSession
talking to the simulator directly, and the ratio ROS / direct is printed.

Run: ``source scripts/env.sh && python bench/bench_mavlink.py [--steps 40]``.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "mavlink_bridge"
sys.path.insert(0, str(PKG))
os.environ["PYTHONPATH"] = str(PKG) + os.pathsep + os.environ.get("PYTHONPATH", "")
os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sar_interfaces.msg import RasterField, SearchArea  # noqa: E402

from sar_common import names  # noqa: E402
from sar_common.geodesy import GeoAnchor  # noqa: E402
from sar_common.grid import GridSpec  # noqa: E402
from sar_common.ros import qos  # noqa: E402
from sar_common.ros.conversions import anchor_to_msg, polygon_to_msg, raster_to_msg  # noqa: E402

HOME = GeoAnchor(45.2368, 14.2031, 100.0)
DOMAIN = 79
PORT_ROS, PORT_DIRECT = 14690, 14691
THRESHOLD = 0.02      # [m/s]
SPEED = 1.0           # [m/s] step amplitude
PHYSICS_HZ, TELEMETRY_HZ = 100.0, 50.0


def _percentiles(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def _sim(port: int, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_uav.px4_sim", "--listen", f"udpin:127.0.0.1:{port}",
         "--home", str(HOME.latitude), str(HOME.longitude), str(HOME.altitude), "--start-height", "30",
         "--rate", str(PHYSICS_HZ), "--telemetry-rate", str(TELEMETRY_HZ), "--duration", "300"],
        stdout=open(log, "w"), stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def bench_ros(steps: int, period: float, logdir: Path) -> list[float]:
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN)
    sim = _sim(PORT_ROS, logdir / "bench_sim_ros.log")
    bridge = subprocess.Popen(
        [sys.executable, "-m", "mavlink_bridge.bridge_node", "--ros-args",
         "--params-file", str(PKG / "config" / "mavlink_bridge.yaml"),
         "-p", "uav_id:=uav0", "-p", f"connection_url:=udpout:127.0.0.1:{PORT_ROS}",
         "-p", f"telemetry_rate:={TELEMETRY_HZ}", "-p", "publish_rate:=0.0", "-p", "publish_tf:=false"],
        stdout=open(logdir / "bench_bridge.log", "w"), stderr=subprocess.STDOUT)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("bench_mavlink", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    latest: dict = {}

    def on_odom(msg: Odometry) -> None:
        latest["t"] = time.monotonic()
        latest["vx"] = msg.twist.twist.linear.x   # yaw 0: body x is east

    node.create_subscription(Odometry, names.uav_topic("uav0", names.ODOMETRY), on_odom, qos.RELIABLE)
    pub = node.create_publisher(TwistStamped, names.uav_topic("uav0", names.SETPOINT), qos.RELIABLE)
    area_pub = node.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
    terrain_pub = node.create_publisher(RasterField, names.TERRAIN_ELEVATION, qos.LATCHED)
    area = SearchArea(anchor=anchor_to_msg(HOME), max_altitude=200.0, min_height_above_terrain=5.0)
    area.flight_area = polygon_to_msg(np.array([[-2000, -2000], [2000, -2000], [2000, 2000], [-2000, 2000]], float))
    area_pub.publish(area)
    grid = GridSpec(-2000.0, -2000.0, 50.0, 80, 80)
    terrain_pub.publish(raster_to_msg(grid, np.zeros(grid.shape), "elevation", "m", HOME, revision=1))

    msg = TwistStamped()
    msg.header.frame_id = names.MAP_FRAME

    def send(vx: float) -> float:
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.twist.linear.x = vx
        t = time.monotonic()
        pub.publish(msg)
        return t

    def spin_for(seconds: float, vx: float | None = None, rate: float = 10.0) -> None:
        end = time.monotonic() + seconds
        next_send = 0.0
        while time.monotonic() < end:
            if vx is not None and time.monotonic() >= next_send:
                send(vx)
                next_send = time.monotonic() + 1.0 / rate
            ex.spin_once(timeout_sec=0.001)

    samples: list[float] = []
    try:
        deadline = time.monotonic() + 30.0
        while "vx" not in latest and time.monotonic() < deadline:
            spin_for(0.1)
        if "vx" not in latest:
            raise RuntimeError("no odometry from the bridge (see bench_bridge.log)")
        spin_for(4.0, vx=0.0)  # auto-engage: stream warm-up, OFFBOARD
        sign = 1.0
        for _ in range(steps):
            target = sign * SPEED
            v0 = latest["vx"]
            t_pub = send(target)
            t_seen = None
            end = t_pub + period
            next_send = t_pub + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.0005)
                if t_seen is None and latest["t"] > t_pub and (latest["vx"] - v0) * sign > THRESHOLD:
                    t_seen = latest["t"]
                if time.monotonic() >= next_send:  # keep the controller's 10 Hz going
                    send(target)
                    next_send = time.monotonic() + 0.1
            if t_seen is not None:
                samples.append(t_seen - t_pub)
            sign = -sign
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        _stop(bridge)
        _stop(sim)
    return samples


def bench_direct(steps: int, period: float, logdir: Path) -> list[float]:
    from mavlink_bridge.session import AutopilotSession, SessionConfig

    sim = _sim(PORT_DIRECT, logdir / "bench_sim_direct.log")
    cfg = SessionConfig(telemetry_rate=TELEMETRY_HZ)
    session = AutopilotSession.open(f"udpout:127.0.0.1:{PORT_DIRECT}", cfg)
    seen = threading.Event()
    state = {"v0": 0.0, "sign": 1.0, "t_pub": 0.0, "t": None}

    def on_msg(m) -> None:
        if m.get_type() == "GLOBAL_POSITION_INT" and state["t"] is None and state["t_pub"]:
            if (m.vy * 0.01 - state["v0"]) * state["sign"] > THRESHOLD:  # NED vy = east
                state["t"] = time.monotonic()
                seen.set()

    session.add_message_callback(on_msg)
    samples: list[float] = []
    try:
        session.start()
        if not session.wait_for_heartbeat(10.0):
            raise RuntimeError("no heartbeat from the simulator")
        stop = threading.Event()
        target = {"v": 0.0}

        def ros_side() -> None:  # 10 Hz refresh, as a controller would
            while not stop.is_set():
                session.set_velocity_target((0.0, target["v"], 0.0), 0.0)
                stop.wait(0.1)

        feeder = threading.Thread(target=ros_side, daemon=True)
        feeder.start()
        if not session.start_offboard(timeout=10.0):
            raise RuntimeError("simulator did not enter OFFBOARD")
        time.sleep(1.0)
        sign = 1.0
        for _ in range(steps):
            v = session.telemetry().velocity_ned
            state.update(v0=v[1], sign=sign, t=None)
            seen.clear()
            target["v"] = sign * SPEED
            state["t_pub"] = time.monotonic()
            session.set_velocity_target((0.0, target["v"], 0.0), 0.0)
            if seen.wait(period):
                samples.append(state["t"] - state["t_pub"])
            time.sleep(max(0.0, period - (time.monotonic() - state["t_pub"])))
            sign = -sign
        stop.set()
        feeder.join(2.0)
    finally:
        session.close()
        _stop(sim)
    return samples


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--period", type=float, default=0.6, help="seconds between steps")
    parser.add_argument("--logdir", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")))
    args = parser.parse_args()
    ros = bench_ros(args.steps, args.period, args.logdir)
    direct = bench_direct(args.steps, args.period, args.logdir)
    if len(ros) < args.steps // 2 or len(direct) < args.steps // 2:
        print(f"too few samples: ros {len(ros)}, direct {len(direct)} of {args.steps}")
        return 1
    r50, r95 = _percentiles(ros)
    d50, d95 = _percentiles(direct)
    print(f"simulator: physics step {1e3 / PHYSICS_HZ:.1f} ms, telemetry period {1e3 / TELEMETRY_HZ:.1f} ms "
          f"(floor about {1e3 / PHYSICS_HZ:.0f} to {2e3 / PHYSICS_HZ + 1e3 / TELEMETRY_HZ:.0f} ms)")
    print(f"ROS setpoint -> bridge -> simulator -> bridge -> ROS odom: median {r50:.1f} ms, p95 {r95:.1f} ms "
          f"({len(ros)} steps)")
    print(f"direct MAVLink (AutopilotSession <-> simulator):          median {d50:.1f} ms, p95 {d95:.1f} ms "
          f"({len(direct)} steps)")
    print(f"ratio ROS / direct: median {r50 / d50:.2f}, p95 {r95 / d95:.2f}; "
          f"ROS overhead median {r50 - d50:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
