"""Running the mission's roles on namespace hosts, and reading their recordings back.

Each role is the real ``run_mission`` command started under ``ip netns exec``; the
recordings are read with the ``mcap`` library and rclpy's deserializer (not the project's
own reader).
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from netns_testlib import Host
from wait_testlib import scaled

PROGRESS = re.compile(r"\[mission\] t =\s*([0-9.]+)")
REPO = Path(__file__).resolve().parents[2]
DEFAULT_MISSION = REPO / "src" / "sar_mission" / "config" / "default_mission.yaml"
TWO_UAV_MISSION = REPO / "src" / "sar_mission" / "config" / "two_uav_mission.yaml"
SPLIT_DOMAIN = 74     # inside the test's namespaces (isolated anyway)


@dataclass
class RoleRun:
    host: Host
    args: list[str]
    out: Path
    log: Path
    popen: subprocess.Popen | None = None
    sim_time: float = 0.0
    lines: list[str] = field(default_factory=list)

    def start(self) -> None:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        from sar_mission.processes import find_executable

        command = self.host.exec_prefix() + [str(find_executable("sar_mission", "run_mission")), *self.args,
                                              "--out", str(self.out)]
        self.popen = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      stdin=subprocess.DEVNULL, start_new_session=True, env=dict(os.environ))
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        with open(self.log, "w", encoding="utf-8") as handle:
            for line in self.popen.stdout:
                handle.write(line)
                handle.flush()
                self.lines.append(line)
                match = PROGRESS.search(line)
                if match:
                    self.sim_time = max(self.sim_time, float(match.group(1)))

    def stop(self) -> None:
        """Stop the harness (it stops its nodes) and, if it hangs, its whole process group."""
        if self.popen is None or self.popen.poll() is not None:
            return
        for sig, grace in ((signal.SIGINT, 60.0), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                return
            try:
                self.popen.wait(timeout=grace)
                return
            except subprocess.TimeoutExpired:
                continue

    def result(self) -> dict[str, Any]:
        with open(self.out / "result.json", encoding="utf-8") as handle:
            return json.load(handle)


def role_args(config: Path, duration: float, domain_id: int, role: str, peers: list[str],
              uavs: list[str] = ()) -> list[str]:
    args = ["--config", str(config), "--duration", str(duration), "--domain-id", str(domain_id), "--role", role]
    for uav in uavs:
        args += ["--uav", uav]
    for peer in peers:
        args += ["--peer", peer]
    return args


def run_roles(runs: list[RoleRun], timeout: float, during: Callable[[list[RoleRun]], None] | None = None) -> None:
    """Start every role, call ``during`` (it may act on the link while they run), wait for
    all to exit within ``scaled(timeout)`` wall seconds; whatever is left is stopped."""
    try:
        for run in runs:
            run.start()
        if during is not None:
            during(runs)
        deadline = time.monotonic() + scaled(timeout)
        for run in runs:
            remaining = max(deadline - time.monotonic(), 1.0)
            try:
                run.popen.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                pass
    finally:
        for run in runs:
            run.stop()
    for run in runs:
        assert run.popen.returncode == 0, f"{run.args} exited {run.popen.returncode}:\n{''.join(run.lines[-30:])}"


def wait_until(predicate: Callable[[], bool], timeout: float, what: str, step: float = 0.2) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(step)


def read_mcap(path: Path, topics: set[str]) -> dict[str, list[tuple[int, Any]]]:
    """{topic: [(log time ns, message)]} of ``topics``, decoded by rclpy from the raw CDR."""
    import importlib

    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    def get_message(name: str) -> Any:  # "pkg/msg/Type"
        package, _, type_name = name.split("/")
        return getattr(importlib.import_module(f"{package}.msg"), type_name)

    out: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
    types: dict[str, Any] = {}
    with open(path, "rb") as handle:
        for _schema, channel, message in make_reader(handle).iter_messages(topics=list(topics)):
            if channel.topic not in types:
                types[channel.topic] = get_message(_schema.name)
            out[channel.topic].append((message.log_time, deserialize_message(message.data, types[channel.topic])))
    return out


def mission_events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(msg.data) for _, msg in read_mcap(path, {"/mission/events"})["/mission/events"]]


def summary_of(run_dir: Path) -> dict:
    with open(run_dir / "summary.json", encoding="utf-8") as handle:
        return json.load(handle)


def ground_and_onboard(tmp_path: Path, net, mission: Path, duration: float) -> list[RoleRun]:
    ground, aircraft = net.hosts
    return [
        RoleRun(ground, role_args(mission, duration, SPLIT_DOMAIN, "ground", [aircraft.address]),
                tmp_path / "ground", tmp_path / "ground.log"),
        RoleRun(aircraft, role_args(mission, duration, SPLIT_DOMAIN, "onboard", [ground.address], ["uav0"]),
                tmp_path / "onboard", tmp_path / "onboard.log"),
    ]
