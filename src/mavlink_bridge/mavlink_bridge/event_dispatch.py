"""The session's events ``(level, text)`` delivered on their own thread (no ROS): the
caller's callback then never runs under the session's locks nor delays the I/O thread."""
from __future__ import annotations

import queue
import sys
import threading

from mavlink_bridge.session_types import EventCallback


class EventDispatcher:
    """:meth:`emit` queues an event (nothing without a callback); :attr:`thread` hands
    them to ``callback`` in order until :meth:`stop`."""

    def __init__(self, callback: EventCallback | None, name: str = "mavlink-events") -> None:
        self._callback = callback
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)

    def emit(self, level: str, text: str) -> None:
        if self._callback is not None:
            self._queue.put((level, text))

    def stop(self) -> None:
        """The thread ends after the events queued so far."""
        self._queue.put(None)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._callback(*item)
            except Exception as exc:  # a logging callback must never stop the session ...
                # ... nor lose the event silently (the bridge once lost every warning so)
                print(f"mavlink session: event callback failed on ({item[0]}) {item[1]!r}: {exc!r}",
                      file=sys.stderr, flush=True)
