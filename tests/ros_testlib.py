"""The test side of a ROS test: one rclpy participant in its own context and domain.

Every node test drives the node under test (a separate process) from one of these: an
rclpy context on the test's ROS domain (the ``ros_domain`` fixture of tests/conftest.py
hands each test its own), a node, and an executor the test spins while it waits for a
condition. Waits are conditions with generous bounds, never fixed sleeps, and a node
process that exits while the test waits fails it at once with its log.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from wait_testlib import scaled


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    """The environment of a node process on ``domain_id``."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **extra)


def unbuffered_ros_env(domain_id: int) -> dict[str, str]:
    """:func:`ros_env` with the node's output and log lines unbuffered (its log is read live)."""
    env = ros_env(domain_id, PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return env


def start_recorder(output: Path, domain_id: int, log_path: Path, params: dict[str, str] | None = None,
                   params_file: Path | None = None) -> subprocess.Popen:
    """The recorder as its own process (``python -m mission_recorder.recorder_node``): the
    recorder tests' node under test, and a real reliable reader of anything for the others."""
    cmd = [sys.executable, "-m", "mission_recorder.recorder_node", "--ros-args"]
    if params_file is not None:
        cmd += ["--params-file", str(params_file)]
    cmd += ["-p", f"output:={output}"]
    for key, value in (params or {}).items():
        cmd += ["-p", f"{key}:={value}"]
    env = unbuffered_ros_env(domain_id)
    log = open(log_path, "wb")  # noqa: SIM115 - the child owns it
    try:
        return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        log.close()


def read_log(path: Path | None) -> str:
    if path is None or not path.exists():
        return ""
    return path.read_text(errors="replace")


class RosSession:
    """An rclpy context + node + executor of the test process, on its own domain."""

    def __init__(self, domain_id: int, name: str = "test_driver") -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.watched: list[tuple[subprocess.Popen, Path | None]] = []  # node processes that must stay up

    def watch(self, proc: subprocess.Popen, log_path: Path | None = None) -> subprocess.Popen:
        """Fail any wait at once if ``proc`` exits, with its log."""
        self.watched.append((proc, log_path))
        return proc

    def collect(self, msg_type: Any, topic: str, qos_profile: Any) -> list:
        """Every message received on ``topic``, in arrival order."""
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos_profile)
        return received

    def logs(self) -> str:
        return "\n".join(f"--- {path.name} ---\n{read_log(path)}" for _, path in self.watched if path is not None)

    def _check_watched(self, what: str) -> None:
        for proc, path in self.watched:
            if proc.poll() is not None:
                raise AssertionError(f"{proc.args[:3]} exited with {proc.returncode} while waiting for {what}:\n"
                                     f"{read_log(path)}")

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def poll_until(self, predicate: Callable[[], Any], timeout: float) -> bool:
        """Spin until ``predicate()`` or ``scaled(timeout)`` s; its last value (for tests that assert it)."""
        deadline = time.monotonic() + scaled(timeout)
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def spin_until(self, predicate: Callable[[], Any], timeout: float, what: str = "a condition") -> None:
        """Spin until ``predicate()``; AssertionError (with the watched logs) after
        ``scaled(timeout)`` s or as soon as a watched node process exits."""
        deadline = time.monotonic() + scaled(timeout)
        while time.monotonic() < deadline:
            if predicate():
                return
            self._check_watched(what)
            self.executor.spin_once(timeout_sec=0.02)
        if predicate():
            return
        raise AssertionError(f"timed out after {scaled(timeout):g} s waiting for {what}\n{self.logs()}")

    def wait_for_subscribers(self, publishers: list[Any], timeout: float, proc: subprocess.Popen | None = None,
                             log_path: Path | None = None, what: str = "the node's subscriptions") -> None:
        """Until every publisher has a subscriber (the node under test, ``proc``, is up and matched)."""
        if proc is not None and all(proc is not watched for watched, _ in self.watched):
            self.watch(proc, log_path)
        def missing() -> list[str]:
            return [p.topic_name for p in publishers if p.get_subscription_count() == 0]

        try:
            self.spin_until(lambda: not missing(), timeout, what)
        except AssertionError as exc:
            raise AssertionError(f"no subscriber on {missing()}: {exc}") from None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
