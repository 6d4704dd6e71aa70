"""COMMAND_LONG with COMMAND_ACK matching, retries and timeouts (no ROS): the session's
command sender (MAVSDK's ``MavlinkCommandSender``).

One command at a time: a second caller waits for the first (the ACK names only the
command, so two of the same kind in flight could not be told apart).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

from mavlink_bridge.link import mavlink
from mavlink_bridge.session_types import Channel, CommandResult


@dataclass
class _Pending:
    command: int
    event: threading.Event = field(default_factory=threading.Event)
    result: int | None = None


class CommandSender:
    """Sends COMMAND_LONG through ``channel`` and waits for the ACK that :meth:`on_ack`
    (the I/O thread) hands over. Counts ``commands_sent``, ``command_retries`` and
    ``command_timeouts`` in ``stats`` (the session's)."""

    def __init__(self, channel: Channel, stats: dict[str, int], source_system: int,
                 timeout: float, retries: int) -> None:
        self._channel = channel
        self._stats = stats
        self._source_system = source_system
        self._timeout = timeout
        self._retries = retries
        self._lock = threading.Lock()          # the pending table: I/O thread vs callers
        self._command_lock = threading.Lock()  # one command in flight
        self._pending: dict[int, _Pending] = {}

    def command_long(
        self,
        command: int,
        params: tuple[float, ...] | list[float] = (),
        *,
        timeout: float | None = None,
        retries: int | None = None,
    ) -> CommandResult:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; resend (confirmation + 1) after
        each ``timeout`` without one, up to ``retries`` times. IN_PROGRESS acks extend the
        wait. Refused (result None) while the autopilot's heartbeat is missing."""
        clock = self._channel.clock
        timeout = self._timeout if timeout is None else timeout
        retries = self._retries if retries is None else retries
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("COMMAND_LONG takes at most 7 parameters")
        start = clock()
        with self._command_lock:
            if self._channel.peer() is None:
                return CommandResult(command, None, 0, 0.0, "no heartbeat from the autopilot")
            pending = _Pending(command)
            with self._lock:
                self._pending[command] = pending
            try:
                for attempt in range(retries + 1):
                    if attempt:
                        self._stats["command_retries"] += 1
                    self._channel.send(
                        lambda mav: mav.command_long_send(*self._channel.target(), command, attempt, *p)
                    )
                    self._stats["commands_sent"] += 1
                    deadline = clock() + timeout
                    while True:
                        remaining = deadline - clock()
                        if remaining <= 0 or not pending.event.wait(remaining):
                            break
                        pending.event.clear()
                        if pending.result is None:  # woken by a link loss
                            break
                        if pending.result == mavlink.MAV_RESULT_IN_PROGRESS:
                            deadline = clock() + timeout
                            continue
                        return CommandResult(command, pending.result, attempt + 1, clock() - start)
                    if not self._channel.link_up():
                        break
                self._stats["command_timeouts"] += 1
                reason = "no acknowledgement" if self._channel.link_up() else "autopilot heartbeat lost"
                return CommandResult(command, None, attempt + 1, clock() - start, reason)
            finally:
                with self._lock:
                    self._pending.pop(command, None)

    def on_ack(self, msg) -> bool:
        """A COMMAND_ACK from the autopilot (I/O thread). False when it answers someone
        else's command (another target system): the session then ignores the message."""
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self._source_system):
            return False
        with self._lock:
            pending = self._pending.get(msg.command)
            if pending is not None:
                pending.result = msg.result
                pending.event.set()
        return True

    def fail_pending(self) -> None:
        """The link is lost: fail the command waiting for an ack now instead of after all
        its retries."""
        with self._lock:
            for pending in self._pending.values():
                pending.event.set()
