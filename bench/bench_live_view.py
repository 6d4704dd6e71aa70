"""What the live view costs a mission: the loop's real-time factor with and without viewers.

    python bench/bench_live_view.py [--duration 200] [--stall 10] [--repeat 3]

Flies the default mission four times through the harness (each on its own domain and
port) and prints, for each, the real-time factor of the simulated loop (start-up excluded):

1. ``viz off``: the graph without the visualisation node;
2. ``viz on``: the default graph (viz_node publishing OccupancyGrid/MarkerArray/NavSatFix);
3. ``live, no viewer``: ``--live`` with nobody connected;
4. ``live + slow viewer``: ``--live`` with a Foxglove client that subscribes to every topic
   and reads nothing for ``--stall`` seconds, with the live view's counts for it (offered,
   received, dropped in its queue, the SDK's 'outbox full' warnings).

Beside each factor: the CPU milliseconds per simulated second of the whole graph and of
viz_node and live_view (the harness's per-process meter), steadier than the factors on a
shared machine. The client is Foxglove's own npm packages (tests/live_view/js); it decodes only the first
message of each topic, so its own CPU (on a 2-core machine it shares the graph's cores) stays
out of the figure. Shared machines make the factors noisy: repeat, and compare runs made
one after the other.
"""
from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "live_view"))

import numpy as np  # noqa: E402
from js_client import report, start_client  # noqa: E402
from sar_mission.harness import MissionResult, run_mission  # noqa: E402
from sar_mission.mission_config import default_mission_path, load_mission  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loop_rtf(result: MissionResult) -> float:
    return result.cpu_window_sim_s / result.cpu_window_wall_s if result.cpu_window_wall_s > 0 else float("nan")


def fly(duration: float, domain: int, viz: bool, live: bool, stall: float, out: Path) -> tuple[MissionResult, dict]:
    config = load_mission(default_mission_path())
    config.end_sim_time = duration
    config.viz = viz
    config.live_view = live
    config.live_view_port = free_port()
    holder: dict = {}
    thread = threading.Thread(target=lambda: holder.update(
        result=run_mission(config, out, domain_id=domain, progress=False, report=False)), daemon=True)
    thread.start()
    reports: dict = {}
    if live:
        url = f"ws://127.0.0.1:{config.live_view_port}"
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and thread.is_alive():
            try:
                socket.create_connection(("127.0.0.1", config.live_view_port), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.2)
        clients = {"slow": start_client(url, "--all", "--stall", str(stall), "--stall-after", "/clock",
                                          "--timeout", str(4 * duration))} \
            if stall > 0 else {}
        thread.join()
        for name, process in clients.items():
            process.terminate() if process.poll() is None else None
            try:
                reports[name] = report(process, timeout=30)
            except Exception as exc:  # noqa: BLE001 - a bench reports what it can
                reports[name] = {"error": repr(exc)}
    thread.join()
    return holder["result"], reports


def live_counts(mcap: Path) -> dict[str, str]:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        conns = [c for c in reader.connections if c.topic == "/live_view/status"]
        last = None
        for conn, _, raw in reader.messages(connections=conns):
            last = reader.deserialize(raw, conn.msgtype)
    return {kv.key: kv.value for kv in last.values} if last is not None else {}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=200.0, help="simulated seconds per run")
    parser.add_argument("--stall", type=float, default=10.0, help="wall seconds the slow client reads nothing")
    parser.add_argument("--repeat", type=int, default=3, help="rounds of the four runs (medians printed)")
    args = parser.parse_args()
    runs = [("viz off", False, False, 0.0), ("viz on", True, False, 0.0), ("live, no viewer", True, True, 0.0),
            ("live + slow viewer", True, True, args.stall)]
    factors: dict[str, list[float]] = {label: [] for label, *_ in runs}
    with tempfile.TemporaryDirectory(prefix="bench_live_") as tmp:
        for round_ in range(args.repeat):  # the four runs interleaved, so a neighbour's load hits each alike
            for index, (label, viz, live, stall) in enumerate(runs):
                run_dir = Path(tmp) / f"run{round_}_{index}"
                result, reports = fly(args.duration, 38 + (index % 2), viz, live, stall, run_dir)
                factors[label].append(loop_rtf(result))
                cpu = result.cpu_ms_per_sim_s
                mine = ", ".join(f"{n} {cpu[n]:.1f}" for n in ("viz_node", "live_view") if n in cpu)
                print(f"{label:18s} ok={result.ok} loop real-time factor {loop_rtf(result):5.2f}x "
                      f"(wall {result.wall_time:.1f} s, eta {result.eta:.4f}); CPU ms per simulated s: graph "
                      f"{sum(cpu.values()):.0f}{'; ' + mine if mine else ''}", flush=True)
                if live and stall > 0:
                    counts = live_counts(run_dir / "mission.mcap")
                    slow = reports.get("slow", {})
                    received = sum(t["count"] for t in slow.get("topics", {}).values())
                    clients = {k.split(".")[0] for k in counts if k.startswith("client")}
                    if clients:
                        c = max(clients, key=lambda k: int(counts[f"{k}.subscriptions"]))
                        print(f"  slow client: offered {counts[f'{c}.offered']}, received {received}, "
                              f"dropped in its queue {counts[f'{c}.dropped']}, SDK 'outbox full' warnings "
                              f"{counts['sdk_outbox_full_warnings']}, stalled {slow.get('stalled_s', 0):.1f} s")
    median = {label: float(np.median(v)) for label, v in factors.items()}
    print("median loop real-time factor: " + ", ".join(f"{k} {v:.2f}x" for k, v in median.items()))
    base = median["viz on"]
    print(f"viz on / viz off: {base / median['viz off']:.3f}; live, no viewer / viz on: "
          f"{median['live, no viewer'] / base:.3f}; live + slow viewer / viz on: {median['live + slow viewer'] / base:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
