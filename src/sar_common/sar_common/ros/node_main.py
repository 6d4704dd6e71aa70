"""The body of every node's ``main()``: start, spin until asked to stop, stop cleanly.

One behaviour for the whole graph, which the harness relies on:

- SIGINT and SIGTERM both mean "stop": spinning ends, the node's optional ``finish(executor)``
  and ``close()`` run while the context (and /rosout) is still valid, then rclpy shuts down
  and the process exits 0;
- a parameter the node refuses (out of range, wrong type) is logged as FATAL, exit code 2;
- any other failure to start (a DEM that cannot be read, ...) is logged as FATAL, exit 1;
- a node may set ``failed = True`` to stop itself with exit code 1;
- before its writers go, the node waits (bounded, :data:`ACK_TIMEOUT_S`) until every reader
  acknowledged what it published (:func:`wait_for_acknowledgements`): a reliable sample still
  being repaired is lost for good once its writer is destroyed, so the harness needs no
  settle time before it stops the nodes;
- BLAS runs on one thread (``sar_common.threads``): the graph's parallelism is its processes.

Executor: rclpy's C++ ``EventsExecutor`` by default: it dispatches each message from the
middleware's listener without rebuilding a wait set in Python, which cost the
SingleThreadedExecutor most of a lockstep step (bench/bench_mission.py measures both).
It supports subscriptions, timers, services and clients, not guard conditions (use a
one-shot timer instead). ``SAR_EXECUTOR=single`` selects the SingleThreadedExecutor for
the whole graph, e.g. to compare the two; a node may pass its own ``executor_factory``.
"""
from __future__ import annotations

import inspect
import os
import signal
import threading
import time
from typing import Any, Callable, Iterable

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions

from sar_common.ros.params import ParameterError
from sar_common.threads import single_threaded_blas

EXECUTOR_ENV = "SAR_EXECUTOR"
EXECUTORS = ("events", "single")

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_PARAMETER = 2
# [wall s] at most, at a node's end, for its readers to acknowledge the last samples (a live
# reader acknowledges within a writer heartbeat, 0.1 s with the project's DDS profile)
ACK_TIMEOUT_S = 3.0
UNACKNOWLEDGED_WARNING = "not yet acknowledged by every reader"  # in the warning that names them


def default_executor(context: Context | None = None) -> Executor:
    """The graph's executor (on ``context``, default the global one): ``EventsExecutor``
    unless ``SAR_EXECUTOR=single``."""
    choice = os.environ.get(EXECUTOR_ENV, "events").strip().lower() or "events"
    if choice not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={choice!r}: expected one of {', '.join(EXECUTORS)}")
    if choice == "single":
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def with_message_info(callback: Callable[[Any, dict], None]) -> Callable[..., None]:
    """A subscription callback that gets ``(message, message_info)`` under every executor.

    rclpy 7.1's EventsExecutor calls a two-argument callback with one ``(message, info)``
    tuple, the Python executors with two arguments: this wrapper accepts both, and shows
    rclpy a two-argument signature so that the info is delivered at all.
    """
    def dispatch(*args: Any) -> None:
        message, info = args if len(args) == 2 else args[0]
        callback(message, info)

    dispatch.__signature__ = inspect.Signature([
        inspect.Parameter("message", inspect.Parameter.POSITIONAL_ONLY),
        inspect.Parameter("info", inspect.Parameter.POSITIONAL_ONLY),
    ])
    return dispatch


def wait_for_acknowledgements(publishers: Iterable[Publisher], timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
    """Wait, ``timeout_s`` wall seconds at most for all of them, until every matched reader
    acknowledged what each publisher published (best-effort publishers need none); the topics
    still unacknowledged, [] when all were. Call it while the context is valid."""
    deadline = time.monotonic() + timeout_s
    unacknowledged = []
    for publisher in publishers:
        remaining = max(deadline - time.monotonic(), 0.0)
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            unacknowledged.append(publisher.topic_name)
    return unacknowledged


def acknowledge_before_close(node: Node, timeout_s: float = ACK_TIMEOUT_S) -> None:
    """:func:`wait_for_acknowledgements` on ``node``'s publishers, a warning naming what was not
    acknowledged (a reader gone silent, e.g. behind a lost link); nothing once rclpy is shut down."""
    if not node.context.ok():
        return
    unacknowledged = wait_for_acknowledgements(node.publishers, timeout_s)
    if unacknowledged:
        node.get_logger().warning(
            f"stopping with samples {UNACKNOWLEDGED_WARNING} after {timeout_s:.1f} s on "
            f"{', '.join(unacknowledged)} (a reader that stopped answering keeps what it has)")


def run_node(
    factory: Callable[[], Node],
    name: str,
    args: list[str] | None = None,
    executor_factory: Callable[[], Executor] = default_executor,
) -> int:
    """Build the node with ``factory`` and spin it; returns the process exit code."""
    single_threaded_blas()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    logger = rclpy.logging.get_logger(name)
    node: Node | None = None
    code = EXIT_OK
    try:
        try:
            node = factory()
        except (ParameterError, ParameterException) as exc:
            logger.fatal(f"bad parameter: {exc}")
            return EXIT_BAD_PARAMETER
        except Exception as exc:  # noqa: BLE001 - whatever stops the start is reported, then we exit
            if stop.is_set():
                return EXIT_OK  # asked to stop while starting: not a failure
            logger.fatal(f"cannot start: {exc}")
            return EXIT_FAILED
        try:
            executor = executor_factory()
        except ValueError as exc:
            logger.fatal(f"cannot start: {exc}")
            return EXIT_FAILED
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and not getattr(node, "failed", False):
            executor.spin_once(timeout_sec=0.1)
        if getattr(node, "failed", False):
            code = EXIT_FAILED
        finish = getattr(node, "finish", None)
        if callable(finish):
            finish(executor)
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            acknowledge_before_close(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
