"""The session's telemetry upkeep on its own (mavlink_bridge.telemetry_health): stream and
HOME_POSITION requests, stale position, TIMESYNC, with a fake host, a fake clock and the
worker's jobs run by the test."""
import collections

from mavlink_bridge.link import mavlink
from mavlink_bridge.session_types import Channel, CommandResult, SessionConfig
from mavlink_bridge.telemetry import VehicleTelemetry
from mavlink_bridge.telemetry_health import TelemetryHealth

ENC = mavlink.MAVLink(None)


class Rig:
    def __init__(self, accept=(), **config):
        self.link = True
        self.telemetry = VehicleTelemetry()
        self.accept = set(accept)  # message ids the autopilot accepts requests for
        self.requests: list[tuple[str, int]] = []
        self.sent: list[tuple[str, tuple]] = []
        self.events: list[tuple[str, str]] = []
        self.jobs: list = []
        self.stats = collections.Counter()
        channel = Channel(self.send, lambda: (1, 1), lambda: self.link, lambda: 0.0)
        self.health = TelemetryHealth(self, SessionConfig(**config), self.stats, channel, lambda: self.telemetry,
                                      lambda level, text: self.events.append((level, text)), self.jobs.append)

    # the host
    def set_message_interval(self, message_id, rate_hz):
        return self._answer("interval", message_id, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)

    def request_message(self, message_id):
        return self._answer("request", message_id, mavlink.MAV_CMD_REQUEST_MESSAGE)

    def _answer(self, kind, message_id, command):
        self.requests.append((kind, message_id))
        result = mavlink.MAV_RESULT_ACCEPTED if message_id in self.accept else mavlink.MAV_RESULT_UNSUPPORTED
        return CommandResult(command, result, 1, 0.0)

    # the link
    def send(self, fn):
        fn(self)

    def timesync_send(self, *args):
        self.sent.append(("timesync", args))

    def run_jobs(self):
        while self.jobs:
            self.jobs.pop(0)()

    def texts(self, level):
        return [text for lvl, text in self.events if lvl == level]


HOME = mavlink.MAVLINK_MSG_ID_HOME_POSITION


def test_home_is_requested_every_period_until_known_and_refusals_are_reported():
    rig = Rig(home_request_period=2.0, timesync_period=0.0)
    h = rig.health
    h.check(10.0, 10.0)
    h.check(11.0, 10.0)           # within the period: no second request
    assert len(rig.jobs) == 1
    rig.run_jobs()
    assert rig.requests == [("request", HOME)] and rig.stats["home_request_failures"] == 1
    assert any("HOME_POSITION request (#1)" in t for t in rig.texts("warn"))
    h.check(12.0, 10.0)
    assert len(rig.jobs) == 1
    rig.telemetry.home_time = 12.5  # it arrived before the job ran: nothing asked
    rig.run_jobs()
    h.check(20.0, 10.0)
    assert rig.requests == [("request", HOME)] and rig.jobs == []


def test_no_request_without_link_and_none_when_streams_are_not_requested():
    rig = Rig()
    rig.link = False
    rig.health.check(10.0, None)
    assert rig.jobs == [] and rig.sent == []
    rig = Rig(request_streams=False, timesync_period=0.0)
    rig.health.check(10.0, 10.0)
    assert rig.jobs == []


def test_timesync_requests_at_their_period_and_the_autopilots_answered():
    rig = Rig(timesync_period=1.0, request_streams=False)
    h = rig.health
    h.check(10.0, 10.0)
    h.check(10.5, 10.0)
    h.check(11.0, 10.0)
    assert rig.sent == [("timesync", (0, 10_000_000_000)), ("timesync", (0, 11_000_000_000))]
    rig.sent.clear()
    h.on_timesync(ENC.timesync_encode(0, 777), 12.0)  # the autopilot asks: answered with our time
    assert rig.sent == [("timesync", (12_000_000_000, 777))]
    rig.sent.clear()
    h.on_timesync(ENC.timesync_encode(5_000_000_000, 11_000_000_000), 11.2)  # the answer to ours
    assert rig.sent == [] and h.timesync.rtt_ms is not None


def test_a_stale_position_is_reported_once_and_its_return_too():
    rig = Rig(position_timeout=1.0, request_streams=False, timesync_period=0.0)
    h = rig.health
    rig.telemetry.global_time = 10.0
    h.check(10.5, 9.0)
    assert not h.position_stale and h.position_age(10.5, 9.0) == 0.5
    h.check(11.5, 9.0)
    h.check(12.0, 9.0)
    assert h.position_stale and rig.stats["position_stale_episodes"] == 1
    assert len([t for t in rig.texts("warn") if "position telemetry stale" in t]) == 1
    rig.telemetry.global_time = 12.1
    h.check(12.2, 9.0)
    assert not h.position_stale and "position telemetry back" in rig.texts("info")


def test_stream_requests_report_the_refused_ones():
    rig = Rig(accept={mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE}, telemetry_rate=25.0)
    rig.health.request_streams()
    assert [kind for kind, _ in rig.requests] == ["interval"] * 8
    warned = rig.texts("warn")
    assert len(warned) == 6
    assert not any(t.startswith(f"stream request {mavlink.MAVLINK_MSG_ID_ATTITUDE} ") for t in warned)
    assert any(t.startswith(f"stream request {HOME} @ 0.5 Hz") for t in warned)
