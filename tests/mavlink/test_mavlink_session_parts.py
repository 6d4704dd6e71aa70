"""The session's parts on their own, against a fake autopilot and no link: the command
sender (COMMAND_LONG, ACK matching, retries), the parameter client and the fence transfer
(mavlink_bridge.command_sender, param_client, fence_transfer)."""
import os
import struct
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from mavlink_testlib import wait_until  # noqa: E402

from mavlink_bridge import fence  # noqa: E402
from mavlink_bridge.command_sender import CommandSender  # noqa: E402
from mavlink_bridge.dialect import Dialect  # noqa: E402
from mavlink_bridge.fence_transfer import FenceTransfer  # noqa: E402
from mavlink_bridge.link import mavlink  # noqa: E402
from mavlink_bridge.param_client import ParamClient  # noqa: E402
from mavlink_bridge.session_types import Channel  # noqa: E402

ENC = mavlink.MAVLink(None)  # builds the autopilot's answers (message objects, nothing sent)
US = 191                     # our system id in these tests (as source_system)
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


class FakeAutopilot:
    """The far end of a Channel: records each send as (mav method, arguments) and hands
    what ``respond(name, args)`` returns to ``deliver`` (the part's I/O-thread entry) at
    once, as if the answer had come back before the caller started waiting."""

    def __init__(self, respond=None, target=(1, 1)):
        self.sent: list[tuple[str, tuple]] = []
        self.up = True
        self.target = target
        self.respond = respond or (lambda name, args: [])
        self.deliver = None

    def channel(self) -> Channel:
        return Channel(self.send, lambda: self.target, lambda: self.up, time.monotonic)

    def send(self, fn) -> None:
        fn(self)

    def __getattr__(self, name):
        if not name.endswith("_send"):
            raise AttributeError(name)

        def record(*args):
            self.sent.append((name, args))
            for msg in self.respond(name, args):
                self.deliver(msg)
        return record

    def names(self) -> list[str]:
        return [name for name, _ in self.sent]


def test_channel_peer_needs_the_heartbeat_and_the_ids():
    ap = FakeAutopilot()
    assert ap.channel().peer() == (1, 1)
    ap.up = False
    assert ap.channel().peer() is None
    ap.up, ap.target = True, None
    assert ap.channel().peer() is None


# --- commands ----------------------------------------------------------------------------
def sender(ap: FakeAutopilot, stats=None, timeout=0.05, retries=2) -> CommandSender:
    stats = {"commands_sent": 0, "command_retries": 0, "command_timeouts": 0} if stats is None else stats
    s = CommandSender(ap.channel(), stats, US, timeout, retries)
    ap.deliver = s.on_ack
    return s


def test_command_accepted_on_the_first_attempt_with_padded_params():
    ap = FakeAutopilot(lambda name, args: [ENC.command_ack_encode(args[2], mavlink.MAV_RESULT_ACCEPTED,
                                                                  target_system=US)])
    stats = {"commands_sent": 0, "command_retries": 0, "command_timeouts": 0}
    result = sender(ap, stats).command_long(ARM, (1.0,))
    assert result.accepted and result.attempts == 1 and result.command == ARM
    (name, args), = ap.sent
    assert name == "command_long_send" and args == (1, 1, ARM, 0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert stats == {"commands_sent": 1, "command_retries": 0, "command_timeouts": 0}


def test_command_without_ack_is_resent_with_rising_confirmation_then_times_out():
    ap = FakeAutopilot()
    stats = {"commands_sent": 0, "command_retries": 0, "command_timeouts": 0}
    result = sender(ap, stats, retries=2).command_long(ARM, (1.0,))
    assert result.result is None and result.attempts == 3 and result.reason == "no acknowledgement"
    assert [args[3] for _, args in ap.sent] == [0, 1, 2]
    assert stats == {"commands_sent": 3, "command_retries": 2, "command_timeouts": 1}
    assert "no acknowledgement after 3 attempt(s)" in result.describe()


def test_command_refusal_is_returned_not_retried():
    ap = FakeAutopilot(lambda name, args: [ENC.command_ack_encode(args[2], mavlink.MAV_RESULT_DENIED)])
    result = sender(ap).command_long(ARM, (1.0,))
    assert result.result == mavlink.MAV_RESULT_DENIED and not result.accepted and result.attempts == 1
    assert "MAV_RESULT_DENIED" in result.describe()


def test_in_progress_extends_the_wait_without_a_resend():
    """The autopilot answers IN_PROGRESS at every reading of a fake clock (0.4 s apart) and
    ACCEPTED from 3.2 s on: far past the 1 s timeout, yet accepted after one send, because
    each IN_PROGRESS restarts the wait (without that the command times out at 1.4 s)."""
    ap = FakeAutopilot()
    now = [0.0]

    def clock() -> float:
        now[0] += 0.4
        if ap.sent:  # the command is out: the autopilot reports as time goes by
            result = mavlink.MAV_RESULT_ACCEPTED if now[0] >= 3.2 else mavlink.MAV_RESULT_IN_PROGRESS
            s.on_ack(ENC.command_ack_encode(ARM, result))
        return now[0]

    stats = {"commands_sent": 0, "command_retries": 0, "command_timeouts": 0}
    s = CommandSender(Channel(ap.send, lambda: ap.target, lambda: ap.up, clock), stats, US, 1.0, 0)
    result = s.command_long(ARM, (1.0,))
    assert result.accepted and result.attempts == 1 and len(ap.sent) == 1
    assert result.elapsed > 1.0 and stats["command_timeouts"] == 0


def test_ack_for_another_system_or_command_does_not_answer():
    ap = FakeAutopilot(lambda name, args: [ENC.command_ack_encode(args[2], mavlink.MAV_RESULT_ACCEPTED,
                                                                  target_system=US + 1),
                                           ENC.command_ack_encode(mavlink.MAV_CMD_NAV_LAND,
                                                                  mavlink.MAV_RESULT_ACCEPTED)])
    s = sender(ap, retries=0)
    result = s.command_long(ARM, (1.0,))
    assert result.result is None
    assert not s.on_ack(ENC.command_ack_encode(ARM, 0, target_system=US + 1))
    assert s.on_ack(ENC.command_ack_encode(ARM, 0, target_system=0))


def test_command_refused_without_heartbeat_and_failed_at_once_on_link_loss():
    ap = FakeAutopilot()
    ap.up = False
    result = sender(ap).command_long(ARM, (1.0,))
    assert result.result is None and result.attempts == 0 and ap.sent == []
    assert result.reason == "no heartbeat from the autopilot"

    ap = FakeAutopilot()
    s = sender(ap, timeout=30.0, retries=5)

    def lose_link():  # the I/O thread's link-loss handler, once the command is in flight
        assert wait_until(lambda: ap.sent, 10.0, 0.005)
        ap.up = False
        s.fail_pending()
    t = threading.Thread(target=lose_link)
    t.start()
    result = s.command_long(ARM, (1.0,))
    t.join()
    assert result.result is None and result.attempts == 1 and result.reason == "autopilot heartbeat lost"


def test_command_takes_at_most_seven_params():
    with pytest.raises(ValueError):
        sender(FakeAutopilot()).command_long(ARM, (0.0,) * 8)


# --- parameters --------------------------------------------------------------------------
def params(ap: FakeAutopilot, dialect=Dialect.PX4, timeout=0.05, retries=1) -> ParamClient:
    p = ParamClient(ap.channel(), lambda: dialect, timeout, retries)
    ap.deliver = p.on_param_value
    return p


def value(name: str, v: float, ptype=mavlink.MAV_PARAM_TYPE_REAL32):
    return ENC.param_value_encode(name.encode(), v, ptype, 1, 0)


def test_read_params_answers_and_none_for_the_unanswered_resending_only_those():
    table = {"MPC_XY_VEL_MAX": 12.0}
    ap = FakeAutopilot(lambda name, args: [value(args[2].decode(), table[args[2].decode()])]
                       if args[2].decode() in table else [])
    got = params(ap, retries=2).read_params(["MPC_XY_VEL_MAX", "NO_SUCH"])
    assert got == {"MPC_XY_VEL_MAX": 12.0, "NO_SUCH": None}
    asked = [args[2].decode() for _, args in ap.sent]
    assert asked == ["MPC_XY_VEL_MAX", "NO_SUCH", "NO_SUCH", "NO_SUCH"]  # 3 tries for the missing one
    assert all(args[:2] == (1, 1) and args[3] == -1 for _, args in ap.sent)


def test_read_params_drops_earlier_answers_and_checks_names():
    ap = FakeAutopilot()
    p = params(ap, retries=0)
    p.on_param_value(value("COM_RC_LOSS_T", 0.5))  # an old answer: not fresh
    assert p.read_params(["COM_RC_LOSS_T"]) == {"COM_RC_LOSS_T": None}
    with pytest.raises(ValueError):
        p.read_params(["X" * 17])
    ap.up = False
    ap.sent.clear()
    assert p.read_params(["COM_RC_LOSS_T"]) == {"COM_RC_LOSS_T": None} and ap.sent == []


def test_set_param_integer_goes_bytewise_to_px4_and_comes_back_decoded():
    def echo(name, args):  # the autopilot reports what it stored, in its own encoding
        return [value(args[2].decode(), args[3], args[4])]
    ap = FakeAutopilot(echo)
    assert params(ap, Dialect.PX4).set_param("NAV_RCL_ACT", 3, integer=True) == 3
    (_, args), = ap.sent
    assert args[4] == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", args[3]) == struct.pack("<i", 3)  # bytewise, not 3.0
    ap.sent.clear()
    assert params(ap, Dialect.ARDUPILOT).set_param("FS_THR_ENABLE", 1, integer=True) == 1
    assert ap.sent[0][1][3] == 1.0  # ArduPilot: the plain float


def test_set_param_without_answer_retries_then_none():
    ap = FakeAutopilot()
    assert params(ap, retries=2).set_param("MIS_TAKEOFF_ALT", 5.0) is None
    assert ap.names() == ["param_set_send"] * 3
    ap.up = False
    ap.sent.clear()
    assert params(ap).set_param("MIS_TAKEOFF_ALT", 5.0) is None and ap.sent == []


# --- fence transfer ----------------------------------------------------------------------
ITEMS = fence.polygon_items([(452368000, 142031000), (452369000, 142031000), (452369000, 142032000)],
                            inclusion=True)
FT = fence.MISSION_TYPE


class FenceAutopilot(FakeAutopilot):
    """Stores an uploaded fence and serves it back, the mission protocol's autopilot side."""

    def __init__(self):
        super().__init__(self.answer)
        self.stored: list = []
        self.count = 0

    def answer(self, name, args):
        if name == "mission_count_send":
            self.count, self.stored = args[2], []
            return [ENC.mission_request_int_encode(US, 0, 0, FT)]
        if name == "mission_item_int_send":
            self.stored.append(ENC.mission_item_int_encode(US, 0, *args[2:]))
            seq = args[2] + 1
            return ([ENC.mission_request_int_encode(US, 0, seq, FT)] if seq < self.count
                    else [ENC.mission_ack_encode(US, 0, mavlink.MAV_MISSION_ACCEPTED, FT)])
        if name == "mission_request_list_send":
            return [ENC.mission_count_encode(US, 0, len(self.stored), FT)]
        if name == "mission_request_int_send":
            return [self.stored[args[2]]]
        return []  # the final MISSION_ACK of a download


def transfer(ap: FakeAutopilot) -> FenceTransfer:
    t = FenceTransfer(ap.channel(), US, 0.05, 1)
    ap.deliver = t.on_message
    return t


def test_fence_upload_then_download_gives_the_items_back():
    ap = FenceAutopilot()
    t = transfer(ap)
    t.upload(ITEMS)
    assert ap.names() == ["mission_count_send"] + ["mission_item_int_send"] * 3
    assert all(args[:2] == (1, 1) for _, args in ap.sent)
    assert t.download() == ITEMS
    assert ap.names()[-1] == "mission_ack_send"


def test_fence_transfer_keeps_only_fence_answers_for_us_and_drops_stale_ones():
    ap = FenceAutopilot()
    t = transfer(ap)
    # someone else's, another mission type, not a mission message: all ignored
    t.on_message(ENC.mission_ack_encode(US + 1, 0, mavlink.MAV_MISSION_DENIED, FT))
    t.on_message(ENC.mission_ack_encode(US, 0, mavlink.MAV_MISSION_DENIED, mavlink.MAV_MISSION_TYPE_MISSION))
    t.on_message(ENC.command_ack_encode(ARM, 0))
    # an answer of an abandoned transfer: dropped when the next one starts
    t.on_message(ENC.mission_ack_encode(US, 0, mavlink.MAV_MISSION_DENIED, FT))
    t.upload(ITEMS)
    assert len(ap.stored) == 3


def test_fence_refused_and_no_heartbeat():
    ap = FakeAutopilot(lambda name, args: [ENC.mission_ack_encode(0, 0, mavlink.MAV_MISSION_DENIED, FT)])
    with pytest.raises(fence.FenceError, match="refused"):
        transfer(ap).upload(ITEMS)
    ap = FakeAutopilot()
    ap.up = False
    with pytest.raises(fence.FenceError, match="no heartbeat"):
        transfer(ap).upload(ITEMS)
    assert ap.sent == []
