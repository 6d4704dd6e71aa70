"""The setpoint stream and the offboard control state machine on their own
(mavlink_bridge.offboard_control): a fake session host, a fake clock, and the worker's jobs
run by the test, so every step is deterministic."""
import collections
import threading

from mavlink_testlib import wait_until

from mavlink_bridge.dialect import Dialect, Mode, set_mode_params
from mavlink_bridge.link import mavlink
from mavlink_bridge.offboard_control import OffboardControl
from mavlink_bridge.session_types import Channel, CommandResult, SessionConfig

SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


class FakeHost:
    """The session as the control sees it: a dialect, the autopilot's mode, and
    DO_SET_MODE answered by ``answer`` (accepted ones change the mode)."""

    def __init__(self, dialect=Dialect.ARDUPILOT, accept=True):
        self.dialect = dialect
        self.mode = Mode.HOLD
        self.accept = accept
        self.commands: list[tuple[int, tuple]] = []

    @property
    def in_offboard(self) -> bool:
        return self.mode is Mode.OFFBOARD

    def command_long(self, command, params=(), *, timeout=None, retries=None) -> CommandResult:
        self.commands.append((command, tuple(params)))
        if not self.accept:
            return CommandResult(command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, 1, 0.0)
        for mode in (Mode.OFFBOARD, Mode.HOLD, Mode.RETURN):  # the modes the control commands
            if tuple(params) == tuple(set_mode_params(self.dialect, mode)):
                self.mode = mode
        return CommandResult(command, mavlink.MAV_RESULT_ACCEPTED, 1, 0.0)

    def wait_for(self, predicate, timeout, poll=0.02) -> bool:
        return wait_until(predicate, timeout, poll)


class Rig:
    def __init__(self, dialect=Dialect.ARDUPILOT, accept=True, **config):
        self.now = 100.0
        self.link = True
        self.host = FakeHost(dialect, accept)
        self.sent: list = []
        self.events: list[tuple[str, str]] = []
        self.jobs: list = []
        self.stats = collections.Counter()
        self.config = SessionConfig(**config)
        channel = Channel(lambda fn: None, lambda: (1, 1), lambda: self.link, lambda: self.now)
        self.control = OffboardControl(self.host, self.config, self.stats, threading.RLock(), channel,
                                       self.sent.append, lambda level, text: self.events.append((level, text)),
                                       self.jobs.append, threading.Event())

    def run_jobs(self) -> None:
        while self.jobs:
            self.jobs.pop(0)()

    def texts(self, level: str) -> list[str]:
        return [text for lvl, text in self.events if lvl == level]


def test_nothing_streams_until_engaged_then_at_once_and_at_the_rate():
    rig = Rig(dialect=Dialect.PX4, setpoint_rate=20.0)
    c = rig.control
    c.set_velocity_target((1.0, 0.0, 0.0))
    assert rig.sent == [] and not c.streaming
    c.engage()
    assert c.want_control and len(rig.jobs) == 1  # the engage job, for the worker
    c.set_velocity_target((1.0, 0.0, 0.0))
    assert len(rig.sent) == 1 and c.streaming    # a new target goes out at once
    rig.now += 0.04
    c.stream(rig.now)
    assert len(rig.sent) == 1                    # unchanged and not due (20 Hz: every 0.05 s)
    rig.now += 0.02
    c.stream(rig.now)
    assert len(rig.sent) == 2 and rig.sent[1] is rig.sent[0]


def test_the_stream_stops_when_the_ros_side_goes_silent():
    rig = Rig(setpoint_timeout=0.5)
    c = rig.control
    c.engage()
    c.set_velocity_target((1.0, 0.0, 0.0))
    rig.now += 0.6
    c.stream(rig.now)
    assert not c.streaming and c.want_control and rig.stats["stream_stops"] == 1
    assert any("streaming stopped" in t for t in rig.texts("warn"))
    n = len(rig.sent)
    rig.now += 1.0
    c.stream(rig.now)
    assert len(rig.sent) == n and rig.stats["stream_stops"] == 1  # reported once


def test_no_stream_without_link():
    rig = Rig()
    rig.control.engage()
    rig.link = False
    rig.control.set_velocity_target((1.0, 0.0, 0.0))
    assert rig.sent == [] and rig.stats["stream_stops"] == 0


def engaged(rig: Rig) -> OffboardControl:
    c = rig.control
    c.engage()
    c.set_velocity_target((1.0, 0.0, 0.0))
    rig.run_jobs()
    assert rig.host.in_offboard and c.on_mode(Mode.OFFBOARD) is False
    return c


def test_engage_job_enters_offboard_and_reports_it():
    rig = Rig()
    c = engaged(rig)
    assert rig.host.commands == [(SET_MODE, tuple(set_mode_params(Dialect.ARDUPILOT, Mode.OFFBOARD)))]
    assert any("in offboard mode" in t for t in rig.texts("info")) and c.engage_note == ""
    c.poll_engage()
    assert rig.jobs == []  # in OFFBOARD: nothing more to ask


def test_a_mode_change_while_streaming_is_an_override_never_fought():
    rig = Rig(recovery_policy="resume")
    c = engaged(rig)
    rig.host.mode = Mode.POSITION
    assert c.on_mode(Mode.POSITION) is True
    c.on_left_offboard(Mode.POSITION)
    assert not c.want_control and "override" in c.suspended_reason and rig.stats["overrides"] == 1
    c.poll_engage()
    assert rig.jobs == []
    c.set_velocity_target((1.0, 0.0, 0.0))
    rig.now += 1.0
    c.stream(rig.now)
    assert not c.streaming


def test_a_failsafe_after_the_stream_stopped_resumes_with_policy_resume_only():
    for policy, keeps in (("resume", True), ("hold", False)):
        rig = Rig(recovery_policy=policy, setpoint_timeout=0.5)
        c = engaged(rig)
        rig.now += 0.6
        c.stream(rig.now)  # ROS silent: the stream stops, the autopilot fails safe
        rig.host.mode = Mode.HOLD
        assert c.on_mode(Mode.HOLD) is True
        c.on_left_offboard(Mode.HOLD)
        assert c.want_control is keeps
        assert ("failsafe" in c.suspended_reason) is not keeps


def test_a_failsafe_before_the_io_thread_saw_the_stream_stop_is_still_the_failsafe():
    """On a busy machine the autopilot's offboard-loss failsafe can come before the I/O
    thread's next stream(): the stale target says the stream had stopped."""
    rig = Rig(recovery_policy="hold", setpoint_timeout=0.5)
    c = engaged(rig)
    rig.now += 0.6  # ROS silent, and no stream() since
    assert c.streaming
    sent = len(rig.sent)
    rig.host.mode = Mode.HOLD
    assert c.on_mode(Mode.HOLD) is True
    c.on_left_offboard(Mode.HOLD)
    assert not c.streaming and rig.stats["stream_stops"] == 1 and len(rig.sent) == sent
    assert c.suspended_reason == "autopilot failsafe to hold after the setpoint stream stopped"
    assert [t for t in rig.texts("warn") if "streaming stopped" in t]
    # a fresh target when the autopilot leaves offboard: an override, and nothing more is sent
    rig = Rig(recovery_policy="hold", setpoint_timeout=0.5)
    c = engaged(rig)
    rig.now += 0.4
    sent = len(rig.sent)
    rig.host.mode = Mode.HOLD
    assert c.on_mode(Mode.HOLD) is True
    c.on_left_offboard(Mode.HOLD)
    assert "override" in c.suspended_reason and len(rig.sent) == sent and rig.stats["stream_stops"] == 0


def test_link_loss_with_hold_lets_go_and_commands_hold_on_recovery():
    rig = Rig(recovery_policy="hold")
    c = engaged(rig)
    rig.host.commands.clear()
    rig.link = False
    c.on_link_lost()
    assert not c.want_control
    rig.link = True
    c.on_link_recovered()
    assert "link recovered, policy hold" in c.suspended_reason
    rig.run_jobs()
    assert rig.host.commands == [(SET_MODE, tuple(set_mode_params(Dialect.ARDUPILOT, Mode.HOLD)))]
    assert any(t.startswith("recovery: hold") for t in rig.texts("info"))


def test_link_loss_with_resume_keeps_control_and_engages_again():
    rig = Rig(recovery_policy="resume")
    c = engaged(rig)
    rig.link = False
    c.on_link_lost()
    assert c.want_control
    rig.host.mode = Mode.HOLD
    rig.link = True
    c.on_link_recovered()
    assert len(rig.jobs) == 1
    c.set_velocity_target((1.0, 0.0, 0.0))
    rig.run_jobs()
    assert rig.host.in_offboard and c.suspended_reason == ""


def test_a_link_loss_while_not_flying_changes_nothing():
    rig = Rig(recovery_policy="hold")
    rig.control.on_link_lost()
    rig.control.on_link_recovered()
    assert rig.jobs == [] and rig.texts("info") == ["autopilot heartbeat back"]


def test_offboard_refused_every_time_gives_up_until_engage():
    rig = Rig(accept=False, offboard_attempts=2, offboard_backoff=0.05, offboard_backoff_max=0.05)
    c = rig.control
    c.engage()
    c.set_velocity_target((1.0, 0.0, 0.0))
    rig.run_jobs()
    assert len(rig.host.commands) == 2 and rig.stats["offboard_refusals"] == 2
    assert rig.stats["offboard_give_ups"] == 1
    assert c.control_error.startswith("gave up entering offboard") and not c.want_control
    assert c.suspended_reason == c.control_error
    assert any("not engaging again" in t for t in rig.texts("error"))
    c.poll_engage()
    assert rig.jobs == []
    c.engage()  # the operator: a fresh start
    assert c.control_error == "" and c.want_control and len(rig.jobs) == 1


def test_release_stops_the_stream_and_reports_once():
    rig = Rig()
    c = engaged(rig)
    c.release("landing commanded")
    c.release("again")
    assert not c.want_control and c.suspended_reason == ""
    assert [t for t in rig.texts("info") if t.startswith("released")] == ["released control: landing commanded"]
    rig.now += 1.0
    c.stream(rig.now)
    assert not c.streaming
