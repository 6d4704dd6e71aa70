"""Arming, take-off, landing and modes on their own (mavlink_bridge.action): the commands
and parameters per dialect, and when they let go of control, against a fake host."""
import dataclasses
import math

import pytest

from mavlink_bridge.action import FORCE_MAGIC, Action
from mavlink_bridge.dialect import Dialect, Mode, set_mode_params
from mavlink_bridge.link import mavlink
from mavlink_bridge.session_types import CommandResult
from mavlink_bridge.telemetry import VehicleTelemetry

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LAND = mavlink.MAV_CMD_NAV_LAND


class FakeHost:
    def __init__(self, dialect=Dialect.PX4, refuse=(), **telemetry):
        self.dialect = dialect
        self.refuse = set(refuse)  # commands answered DENIED
        self._t = dataclasses.replace(VehicleTelemetry(), **telemetry)
        self.commands: list[tuple[int, tuple]] = []
        self.released: list[str] = []

    def telemetry(self):
        return dataclasses.replace(self._t)

    def command_long(self, command, params=(), *, timeout=None, retries=None):
        self.commands.append((command, tuple(params)))
        result = mavlink.MAV_RESULT_DENIED if command in self.refuse else mavlink.MAV_RESULT_ACCEPTED
        return CommandResult(command, result, 1, 0.0)


def action(host: FakeHost) -> Action:
    return Action(host, host.released.append)


def same(a: tuple, b: tuple) -> bool:  # NaN-aware parameter comparison
    return len(a) == len(b) and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))


def test_arm_and_disarm_with_and_without_force():
    host = FakeHost()
    a = action(host)
    a.arm()
    a.arm(force=True)
    a.disarm(force=True)
    assert host.commands == [(ARM, (1.0, 0.0)), (ARM, (1.0, FORCE_MAGIC)), (ARM, (0.0, FORCE_MAGIC))]
    assert host.released == []


def test_an_accepted_mode_other_than_offboard_lets_go_a_refused_one_does_not():
    host = FakeHost(Dialect.ARDUPILOT)
    a = action(host)
    assert a.set_mode(Mode.HOLD).accepted and host.released == ["mode hold commanded"]
    assert host.commands == [(SET_MODE, tuple(set_mode_params(Dialect.ARDUPILOT, Mode.HOLD)))]
    a.set_mode(Mode.OFFBOARD)
    assert host.released == ["mode hold commanded"]
    host.refuse = {SET_MODE}
    assert not a.return_to_launch().accepted and host.released == ["mode hold commanded"]
    assert host.commands[-1] == (SET_MODE, tuple(set_mode_params(Dialect.ARDUPILOT, Mode.RETURN)))


def test_land_lets_go_once_accepted():
    host = FakeHost(refuse={LAND})
    action(host).land()
    assert host.released == []
    host.refuse = set()
    action(host).land()
    assert host.released == ["landing commanded"] and host.commands[-1][0] == LAND


def test_px4_takeoff_needs_home_and_gives_an_amsl_altitude():
    host = FakeHost(Dialect.PX4)
    result = action(host).takeoff(10.0)
    assert result.result is None and "home altitude unknown" in result.reason and host.commands == []
    host = FakeHost(Dialect.PX4, home_altitude=488.0)
    assert action(host).takeoff(10.0).accepted
    (command, params), = host.commands
    assert command == TAKEOFF and same(params, (-1, 0, 0, math.nan, math.nan, math.nan, 498.0))


def test_ardupilot_takeoff_enters_guided_first_and_stops_if_refused():
    host = FakeHost(Dialect.ARDUPILOT, mode=Mode.HOLD)
    assert action(host).takeoff(10.0).accepted
    assert [c for c, _ in host.commands] == [SET_MODE, TAKEOFF]
    assert host.commands[0][1] == tuple(set_mode_params(Dialect.ARDUPILOT, Mode.OFFBOARD))
    assert same(host.commands[1][1], (0, 0, 0, math.nan, 0, 0, 10.0))  # relative to home
    host = FakeHost(Dialect.ARDUPILOT, mode=Mode.OFFBOARD)
    action(host).takeoff(5.0)
    assert [c for c, _ in host.commands] == [TAKEOFF]
    host = FakeHost(Dialect.ARDUPILOT, refuse={SET_MODE}, mode=Mode.HOLD)
    result = action(host).takeoff(5.0)
    assert result.command == SET_MODE and not result.accepted and [c for c, _ in host.commands] == [SET_MODE]


def test_bad_height_and_unknown_dialect_are_errors():
    with pytest.raises(ValueError):
        action(FakeHost()).takeoff(0.0)
    with pytest.raises(ValueError):
        action(FakeHost()).takeoff(math.nan)
    with pytest.raises(RuntimeError, match="dialect unknown"):
        action(FakeHost(dialect=None)).set_mode(Mode.HOLD)
