"""The body of every node's ``main()``: start, spin until asked to stop, stop cleanly.

One behaviour for the whole graph, which the harness relies on:

- SIGINT and SIGTERM both mean "stop": spinning ends, the node's optional ``finish(executor)``
  and ``close()`` run while the context (and /rosout) is still valid, then rclpy shuts down
  and the process exits 0;
- a parameter the node refuses (out of range, wrong type) is logged as FATAL, exit code 2;
- any other failure to start (a DEM that cannot be read, ...) is logged as FATAL, exit 1;
- a node may set ``failed = True`` to stop itself with exit code 1.
"""
from __future__ import annotations

import signal
import threading
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sar_common.ros.params import ParameterError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_PARAMETER = 2


def run_node(
    factory: Callable[[], Node],
    name: str,
    args: list[str] | None = None,
    executor_factory: Callable[[], Executor] = SingleThreadedExecutor,
) -> int:
    """Build the node with ``factory`` and spin it; returns the process exit code."""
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
        executor = executor_factory()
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
            node.destroy_node()
        rclpy.try_shutdown()
    return code
