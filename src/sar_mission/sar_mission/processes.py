"""Starting, watching and stopping the node processes of a mission (no rclpy import).

Each node runs in its own process and process group, with its output in a log file.
Stopping goes SIGINT -> SIGTERM -> SIGKILL with a grace period at each stage, so a hung
node never keeps the harness from finishing (and from closing the recording).
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


class ExecutableNotFound(RuntimeError):
    pass


def find_executable(package: str, executable: str) -> Path:
    """Installed ``lib/<package>/<executable>``, what ``ros2 run`` starts."""
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise ExecutableNotFound(
            f"package '{package}' is not installed: run scripts/setup.sh (or colcon build) first"
        ) from exc
    path = prefix / "lib" / package / executable
    if not os.access(path, os.X_OK):
        raise ExecutableNotFound(f"executable '{executable}' of package '{package}' not found at {path}")
    return path


@dataclass
class NodeProcess:
    """One node process of the mission."""

    name: str
    command: list[str]
    log_path: Path
    env: dict[str, str]
    popen: subprocess.Popen | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(
            self.command,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=self.env,
            start_new_session=True,  # own process group: signals reach the node and its children
        )

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def signal(self, sig: int) -> None:
        if self.running():
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> bool:
        if self.popen is None:
            return True
        try:
            self.popen.wait(timeout=timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def stop(self, grace: float = 5.0) -> int | None:
        """Stop the process; returns its exit code (negative: killed by that signal)."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, 2.0)):
            if not self.running():
                break
            self.signal(sig)
            self.wait(wait)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.returncode

    def cpu_seconds(self) -> float | None:
        """CPU time (user + system) of every live process in the node's process group: the
        wheels' bootstrap may re-execute Python as a child, and a node may fork helpers."""
        if not self.running():
            return None
        return process_group_cpu_seconds(self.popen.pid)

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def process_group_cpu_seconds(pgid: int) -> float:
    """User + system CPU seconds of the live processes of group ``pgid`` (Linux /proc)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except OSError:
            continue  # exited meanwhile
        # after the command: state ppid pgrp session ... utime (index 11) stime (12)
        if int(fields[2]) == pgid:
            total += int(fields[11]) + int(fields[12])
    return total / ticks


def stop_all(processes: list[NodeProcess], grace: float = 5.0) -> dict[str, int | None]:
    """Stop processes in the given order, in parallel stages, and return their exit codes."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        for process in processes:
            process.signal(sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.running() for p in processes):
            time.sleep(0.05)
    for process in processes:
        process.stop(grace=0.5)
    return {p.name: p.returncode for p in processes}
