"""Shared set-up of the MAVLink tests: MAVLink 2 framing in this process and its children."""
from __future__ import annotations

import os
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from mavlink_bridge.session import AutopilotSession, SessionConfig  # noqa: E402
from sim_uav.px4_sim import VehicleSim  # noqa: E402
from wait_testlib import wait_until  # noqa: E402,F401 - the MAVLink tests' wait, from the shared one

HOST = "127.0.0.1"


def home_known(session) -> bool:
    """Whether a PX4 take-off can be commanded: it needs HOME_POSITION (no guess from the position)."""
    return session.telemetry().home_altitude is not None


FAST = dict(heartbeat_period=0.2, heartbeat_timeout=0.6, command_timeout=0.3, command_retries=2,
            setpoint_timeout=0.3, engage_timeout=5.0)


class Streamer:
    """Plays the ROS side: refreshes the session's velocity target at a rate."""

    def __init__(self, session, velocity_ned=(1.0, 0.0, 0.0), rate=10.0):
        self.session, self.velocity, self.period = session, velocity_ned, 1.0 / rate
        self._stop = threading.Event()
        self.first = self.last = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.session.set_velocity_target(self.velocity, 0.0)
            self.last = time.monotonic()
            if self.first is None:
                self.first = self.last
            self._stop.wait(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)

    def __exit__(self, *exc):
        self.stop()


def engaged(sim_factory, session_factory, port, **session_cfg):
    """A simulator airborne at 10 m in AUTO.LOITER (COM_OF_LOSS_T 0.5 s) and a session with it."""
    sim = sim_factory(port, start_height=10.0, heartbeat_rate=5.0, params={"COM_OF_LOSS_T": 0.5})
    s = session_factory(f"udpout:{HOST}:{port}", **{**FAST, **session_cfg})
    assert s.wait_for_heartbeat(3.0)
    return sim, s


@pytest.fixture
def sim_factory():
    """Start in-process simulators; all are stopped at the end of the test."""
    made: list[VehicleSim] = []

    def make(port: int, **kwargs) -> VehicleSim:
        kwargs.setdefault("telemetry_rate", 25.0)
        sim = VehicleSim([f"udpin:{HOST}:{port}"], **kwargs).start()
        made.append(sim)
        return sim

    yield make
    for sim in made:
        sim.stop()


@pytest.fixture
def session_factory():
    """Open sessions (with their event log); all are closed at the end of the test."""
    made: list[AutopilotSession] = []

    def make(url: str, **config) -> AutopilotSession:
        events: list[tuple[str, str]] = []
        session = AutopilotSession.open(url, SessionConfig(**config), on_event=lambda lv, tx: events.append((lv, tx)))
        session.events = events
        made.append(session.start())
        return session

    yield make
    for session in made:
        session.close()
