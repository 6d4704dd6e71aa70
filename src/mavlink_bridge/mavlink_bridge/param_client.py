"""Autopilot parameters (no ROS): PARAM_REQUEST_READ / PARAM_SET and the PARAM_VALUE
answers, PX4's bytewise integers encoded and decoded (:mod:`mavlink_bridge.dialect`).
The session's param plugin, as MAVSDK has one."""
from __future__ import annotations

import threading
from typing import Callable, Iterable

from mavlink_bridge.dialect import Dialect, param_from_wire, param_to_wire
from mavlink_bridge.link import mavlink
from mavlink_bridge.session_types import Channel


class ParamClient:
    """Reads and sets parameters through ``channel``; :meth:`on_param_value` (the I/O
    thread) hands over the answers. ``dialect()`` is the autopilot's, None until heard."""

    def __init__(self, channel: Channel, dialect: Callable[[], Dialect | None],
                 timeout: float, retries: int) -> None:
        self._channel = channel
        self._dialect = dialect
        self._timeout = timeout
        self._retries = retries
        self._params: dict[str, float] = {}
        self._cond = threading.Condition()

    def read_params(self, names: Iterable[str], timeout: float | None = None,
                    retries: int | None = None) -> dict[str, float | None]:
        """Read parameters with PARAM_REQUEST_READ; None for those not answered. Values
        are fresh: earlier answers are dropped first."""
        clock = self._channel.clock
        timeout = self._timeout if timeout is None else timeout
        retries = self._retries if retries is None else retries
        names = [str(n) for n in names]
        for name in names:
            if not 0 < len(name) <= 16:
                raise ValueError(f"parameter name {name!r}: 1 to 16 characters")
        with self._cond:
            for name in names:
                self._params.pop(name, None)
        for _ in range(retries + 1):
            missing = [n for n in names if n not in self._params]
            if not missing or self._channel.peer() is None:
                break
            for name in missing:  # only the missing ones: the others are answered already
                self._channel.send(lambda mav, n=name: mav.param_request_read_send(
                    *self._channel.target(), n.encode(), -1))
            deadline = clock() + timeout
            with self._cond:
                while any(n not in self._params for n in names):
                    remaining = deadline - clock()
                    if remaining <= 0:
                        break
                    self._cond.wait(remaining)
        with self._cond:
            return {n: self._params.get(n) for n in names}

    def set_param(self, name: str, value: float, integer: bool = False) -> float | None:
        """PARAM_SET and wait for the autopilot's PARAM_VALUE; the value it reports (None:
        no answer). Integers go bytewise to PX4, as a plain float to ArduPilot."""
        clock = self._channel.clock
        ptype = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        wire = param_to_wire(self._dialect(), value, integer)
        for _ in range(self._retries + 1):
            if self._channel.peer() is None:
                return None
            with self._cond:
                self._params.pop(name, None)
            self._channel.send(lambda mav: mav.param_set_send(*self._channel.target(),
                                                              name.encode(), wire, ptype))
            deadline = clock() + self._timeout
            with self._cond:
                while name not in self._params and clock() < deadline:
                    self._cond.wait(max(0.0, deadline - clock()))
                if name in self._params:
                    return self._params[name]
        return None

    def on_param_value(self, msg) -> None:
        """A PARAM_VALUE from the autopilot (I/O thread)."""
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        value = param_from_wire(self._dialect(), msg.param_value, msg.param_type)
        with self._cond:
            self._params[name] = value
            self._cond.notify_all()
