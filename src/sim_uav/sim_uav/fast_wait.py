"""A lean wait on a fixed set of subscriptions, for loops that must turn fast.

rclpy's executors rebuild their wait set (and create a timer for every timeout) on each
``spin_once``, which costs a large part of a millisecond; a lockstep loop waits several
times per simulated step. This waiter keeps one wait set over the subscriptions it was
given and dispatches their callbacks itself, the way ``rclpy.wait_for_message`` does.

Do not also spin the node in an executor: interleaving an executor's waits with these
on the same subscriptions was seen to lose wake-ups (rmw_fastrtps). A node served only
by this waiter should be created with ``start_parameter_services=False``.
"""
from __future__ import annotations

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription


MAX_BLOCK_S = 0.1  # [wall s] the longest a wait blocks in rcl before Python runs again


class ShutdownRequested(Exception):
    """The context was shut down (Ctrl-C or rclpy.shutdown) while waiting."""


class SubscriptionWaiter:
    """Waits on ``subscriptions`` and runs their callbacks for every message taken."""

    def __init__(self, node: Node, subscriptions: list[Subscription]) -> None:
        self._subs = list(subscriptions)
        self._context = node.context
        self._sigint = SignalHandlerGuardCondition(context=self._context)
        self._wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, self._context.handle)
        self.blocked_time = 0.0  # wall seconds spent blocked in waits (for overhead figures)
        self.last_info: dict = {}  # rclpy message info of the message being dispatched
        self._stop_requested = False

    def request_stop(self) -> None:
        """Make the next (or the current) wait raise ShutdownRequested: the way to stop the
        loop when this process's signal handlers are not rclpy's (a component container)."""
        self._stop_requested = True
        self._sigint.trigger()

    def spin_once(self, timeout: float) -> int:
        """Wait up to ``timeout`` seconds for messages; dispatch all queued ones; return how many."""
        if self._stop_requested or not self._context.ok():
            raise ShutdownRequested()
        start = time.perf_counter()
        deadline = start + max(timeout, 0.0)
        while True:  # in slices: a Python signal handler (the node's stop) runs between them
            ready = self._wait(min(deadline - time.perf_counter(), MAX_BLOCK_S))
            if ready or self._stop_requested or time.perf_counter() >= deadline or not self._context.ok():
                break
        self.blocked_time += time.perf_counter() - start
        if self._stop_requested or not self._context.ok():
            raise ShutdownRequested()
        taken = 0
        if ready:
            for sub in self._subs:
                if sub.handle.pointer not in ready:
                    continue
                while True:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                    if info is None:
                        break
                    taken += 1
                    self.last_info = info[1]
                    sub.callback(info[0])
        return taken

    def _wait(self, timeout: float) -> list:
        """One rcl wait of at most ``timeout`` seconds; the subscriptions ready."""
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        ws.add_guard_condition(self._sigint.handle)
        ws.wait(max(0, int(timeout * 1e9)))
        return ws.get_ready_entities("subscription")

    def drain(self) -> int:
        """Dispatch whatever is queued without waiting."""
        return self.spin_once(0.0)

    def close(self) -> None:
        self._sigint.destroy()
