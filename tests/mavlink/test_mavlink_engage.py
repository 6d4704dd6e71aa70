"""The arm / take-off / engage state machine (mavlink_bridge.engage) on its own: every
transition, denials, timeouts, retries, a late home position and abort, with a clock and
vehicle snapshots passed in (no sockets, no rclpy)."""
from __future__ import annotations

import dataclasses

import pytest

from mavlink_bridge.engage import (
    CLIMB_FRACTION,
    ENGAGE_GRACE,
    EngageConfig,
    EngageSequence,
    Phase,
    Step,
    VehicleView,
)

CFG = EngageConfig(takeoff_height=20.0, takeoff_timeout=30.0, engage_timeout=10.0, retry_interval=5.0, uav="uav7")
GROUND = VehicleView(dialect="px4", armed=False, on_ground=True, relative_altitude=0.0)


def started(v: VehicleView = GROUND, cfg: EngageConfig = CFG, now: float = 0.0) -> EngageSequence:
    seq = EngageSequence(cfg)
    assert seq.trigger(now, v)
    assert seq.busy and seq.phase is Phase.START
    return seq


def test_px4_from_the_ground_every_transition():
    seq = started()
    assert seq.tick(0.0, GROUND) is Step.PREFLIGHT and seq.phase is Phase.PREFLIGHT
    assert seq.tick(0.1, GROUND) is Step.PREFLIGHT  # asked again until answered
    seq.done(Step.PREFLIGHT, 0.2, True)
    assert seq.phase is Phase.ARM                   # PX4: no GUIDED step
    assert seq.tick(0.2, GROUND) is Step.ARM
    seq.done(Step.ARM, 0.3, True)
    assert seq.phase is Phase.TAKEOFF
    assert seq.tick(0.3, GROUND) is Step.TAKEOFF
    seq.done(Step.TAKEOFF, 0.4, True)
    assert seq.phase is Phase.CLIMB
    low = dataclasses.replace(GROUND, armed=True, on_ground=False, relative_altitude=CLIMB_FRACTION * 20.0 - 0.1)
    assert seq.tick(10.0, low) is None and seq.phase is Phase.CLIMB
    high = dataclasses.replace(low, relative_altitude=CLIMB_FRACTION * 20.0)
    assert seq.tick(11.0, high) is Step.ENGAGE and seq.phase is Phase.ENGAGE
    seq.done(Step.ENGAGE, 11.1, True)
    assert seq.phase is Phase.WAIT_OFFBOARD
    assert seq.tick(12.0, dataclasses.replace(high, want_control=True)) is None and seq.busy
    assert seq.tick(13.0, dataclasses.replace(high, want_control=True, in_offboard=True)) is None
    assert not seq.busy and seq.outcome == "engaged" and seq.failures == 0
    assert seq.drain_log() == [("info", "armed"), ("info", "taking off to 20.0 m"),
                               ("info", "in offboard: the stack flies uav7")]
    assert seq.drain_log() == []


def test_ardupilot_sets_guided_before_arming():
    v = dataclasses.replace(GROUND, dialect="ardupilot")
    seq = started(v)
    assert seq.tick(0.0, v) is Step.PREFLIGHT
    seq.done(Step.PREFLIGHT, 0.0, True)
    assert seq.tick(0.0, v) is Step.SET_GUIDED
    seq.done(Step.SET_GUIDED, 0.0, False)  # its answer does not matter: arming tells
    assert seq.tick(0.0, v) is Step.ARM


def test_armed_in_the_air_engages_at_once_armed_on_the_ground_takes_off():
    air = VehicleView(armed=True, on_ground=False, relative_altitude=30.0)
    seq = started(air)
    assert seq.tick(0.0, air) is Step.ENGAGE
    ground = dataclasses.replace(GROUND, armed=True)
    seq = started(ground)
    assert seq.tick(0.0, ground) is Step.TAKEOFF


def test_the_ground_decision_is_taken_at_the_start():
    """Arming does not lift the aircraft: the take-off decided at the start still follows."""
    seq = started()
    seq.tick(0.0, GROUND)
    seq.done(Step.PREFLIGHT, 0.0, True)
    seq.tick(0.0, GROUND)
    seq.done(Step.ARM, 0.0, True)
    assert seq.tick(0.0, dataclasses.replace(GROUND, on_ground=False, armed=True)) is Step.TAKEOFF


@pytest.mark.parametrize("blocker", [
    {"want_control": True}, {"suspended": True}, {"control_error": True}, {"link_up": False},
])
def test_trigger_refused_while_the_session_holds_it_back(blocker):
    seq = EngageSequence(CFG)
    assert not seq.trigger(0.0, dataclasses.replace(GROUND, **blocker))
    assert not seq.busy
    assert seq.trigger(0.0, GROUND)  # a refused trigger is no start: no retry wait


def test_trigger_refused_without_auto_engage_and_while_running():
    assert not EngageSequence(dataclasses.replace(CFG, auto_engage=False)).trigger(0.0, GROUND)
    seq = started()
    assert not seq.trigger(100.0, GROUND)   # busy
    assert not seq.begin(100.0)             # nor the take-off service


def test_no_dialect_ends_quietly():
    v = dataclasses.replace(GROUND, dialect=None)
    seq = started(v)
    assert seq.tick(0.0, v) is None
    assert not seq.busy and seq.outcome == "no_dialect" and seq.drain_log() == [] and seq.failures == 0


def test_on_the_ground_without_auto_takeoff_waits_for_the_operator():
    seq = started(cfg=dataclasses.replace(CFG, auto_takeoff=False))
    assert seq.tick(0.0, GROUND) is None
    assert not seq.busy and seq.outcome == "waiting_for_takeoff" and seq.failures == 0
    [(level, text)] = seq.drain_log()
    assert level == "warn" and "auto_takeoff is false" in text


def test_preflight_refusal_is_no_launch_failure():
    seq = started()
    seq.tick(0.0, GROUND)
    seq.done(Step.PREFLIGHT, 0.0, False)
    assert not seq.busy and seq.outcome == "preflight_refused" and seq.failures == 0
    assert seq.drain_log() == []  # the node logs the reasons


@pytest.mark.parametrize("step, text", [(Step.ARM, "arming failed: DENIED"), (Step.TAKEOFF, "take-off failed: DENIED")])
def test_denials_end_the_sequence_as_failures(step, text):
    seq = started()
    seq.tick(0.0, GROUND)
    seq.done(Step.PREFLIGHT, 0.0, True)
    if step is Step.TAKEOFF:
        seq.tick(0.0, GROUND)
        seq.done(Step.ARM, 0.0, True)
    assert seq.tick(0.0, GROUND) is step
    seq.done(step, 0.0, False, "DENIED")
    assert not seq.busy and seq.outcome == "failed" and seq.failures == 1
    assert seq.drain_log()[-1] == ("error", text)


def test_climb_timeout():
    v = dataclasses.replace(GROUND, armed=True)
    seq = started(v)
    assert seq.tick(0.0, v) is Step.TAKEOFF
    seq.done(Step.TAKEOFF, 2.0, True)         # the timeout runs from the accepted take-off
    stuck = dataclasses.replace(v, on_ground=False, relative_altitude=5.0)
    assert seq.tick(32.0, stuck) is None and seq.busy
    assert seq.tick(32.1, stuck) is None
    assert not seq.busy and seq.outcome == "failed" and seq.failures == 1
    assert seq.drain_log()[-1] == ("error", "take-off did not reach 19.0 m in 30.0 s")


def test_no_altitude_yet_counts_as_the_ground():
    v = dataclasses.replace(GROUND, armed=True)
    seq = started(v)
    seq.tick(0.0, v)
    seq.done(Step.TAKEOFF, 0.0, True)
    assert seq.tick(1.0, dataclasses.replace(v, relative_altitude=None)) is None and seq.phase is Phase.CLIMB


def test_offboard_timeout_and_session_letting_go():
    air = VehicleView(armed=True, on_ground=False, relative_altitude=30.0)
    seq = started(air)
    seq.tick(0.0, air)
    seq.done(Step.ENGAGE, 1.0, True)
    deadline = 1.0 + CFG.engage_timeout + ENGAGE_GRACE
    assert seq.tick(deadline, air) is None and seq.busy
    assert seq.tick(deadline + 0.01, air) is None
    assert seq.outcome == "failed" and seq.failures == 1
    assert seq.drain_log() == [("error", "did not get into offboard")]
    # the session gives up (or a pilot overrides): the sequence ends quietly, no failure
    seq = started(air)
    seq.tick(0.0, air)
    seq.done(Step.ENGAGE, 0.0, True)
    assert seq.tick(3.0, dataclasses.replace(air, suspended=True)) is None
    assert seq.outcome == "suspended" and seq.failures == 0 and seq.drain_log() == []


def test_retries_at_most_every_retry_interval():
    seq = started(now=100.0)
    seq.tick(100.0, GROUND)
    seq.done(Step.PREFLIGHT, 100.0, True)
    seq.tick(100.0, GROUND)
    seq.done(Step.ARM, 100.5, False, "TEMPORARILY_REJECTED")
    assert not seq.trigger(104.9, GROUND)   # counted from the start of the last attempt
    assert seq.trigger(105.0, GROUND)
    seq.tick(105.0, GROUND)
    seq.done(Step.PREFLIGHT, 105.0, True)
    seq.tick(105.0, GROUND)
    seq.done(Step.ARM, 105.1, False, "DENIED")
    assert seq.failures == 2


def test_late_home_position():
    """The pre-arm checks refuse while HOME_POSITION is missing; the next start after it
    arrived arms, takes off and engages (a small fake autopilot answers the steps)."""
    seq = EngageSequence(CFG)
    vehicle = {"home": False, "armed": False, "alt": 0.0, "offboard": False, "want": False}

    def view() -> VehicleView:
        return VehicleView(armed=vehicle["armed"], on_ground=vehicle["alt"] < 0.5, relative_altitude=vehicle["alt"],
                           in_offboard=vehicle["offboard"], want_control=vehicle["want"])

    def answer(step: Step) -> bool:
        if step is Step.PREFLIGHT:
            return vehicle["home"]
        if step is Step.ARM:
            vehicle["armed"] = True
        elif step is Step.TAKEOFF:
            vehicle["alt"] = 20.0   # climbs within the next tick
        elif step is Step.ENGAGE:
            vehicle["want"] = vehicle["offboard"] = True
        return True

    outcomes, now = [], 0.0
    while now < 30.0:
        if not seq.busy and seq.trigger(now, view()):  # a setpoint every 0.5 s
            outcomes.append((now, "start"))
        while seq.busy:
            step = seq.tick(now, view())
            if step is not None:
                seq.done(step, now, answer(step))
            elif seq.busy:
                break
        if not seq.busy and seq.outcome and (not outcomes or outcomes[-1][1] != seq.outcome):
            outcomes.append((now, seq.outcome))
        if now >= 7.0:
            vehicle["home"] = True   # HOME_POSITION arrives late
        now += 0.5
    assert outcomes == [(0.0, "start"), (0.0, "preflight_refused"), (5.0, "start"), (5.0, "preflight_refused"),
                        (10.0, "start"), (10.0, "engaged")]
    assert seq.failures == 0


def test_abort():
    v = dataclasses.replace(GROUND, armed=True)
    seq = started(v)
    assert seq.tick(0.0, v) is Step.TAKEOFF
    seq.abort("land commanded")     # while the take-off call is in flight
    assert not seq.busy and seq.outcome == "aborted" and seq.failures == 0
    [(level, text)] = seq.drain_log()
    assert level == "warn" and "aborted in takeoff: land commanded" in text
    seq.done(Step.TAKEOFF, 0.1, True)   # the late answer changes nothing
    assert not seq.busy and seq.phase is Phase.IDLE
    assert seq.tick(0.2, v) is None
    seq.abort("again")                  # idle: nothing to abort, nothing logged
    assert seq.drain_log() == [] and seq.outcome == "aborted"


def test_answers_to_other_steps_are_ignored():
    seq = started()
    seq.tick(0.0, GROUND)
    seq.done(Step.ARM, 0.0, True)      # not what the sequence waits for
    assert seq.phase is Phase.PREFLIGHT


def test_takeoff_service_takes_off_without_engaging():
    seq = EngageSequence(dataclasses.replace(CFG, auto_engage=False))
    assert seq.begin(0.0, takeoff_only=True)
    air = VehicleView(armed=True, on_ground=True, relative_altitude=0.0)
    assert seq.tick(0.0, air) is Step.TAKEOFF   # no ground check, no pre-arm checks: the operator's call
    seq.done(Step.TAKEOFF, 0.0, True)
    assert seq.tick(5.0, dataclasses.replace(air, relative_altitude=19.5)) is None
    assert not seq.busy and seq.outcome == "took_off"
    assert seq.drain_log() == [("info", "taking off to 20.0 m")]


@pytest.mark.parametrize("field", ["takeoff_height", "takeoff_timeout", "engage_timeout", "retry_interval"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_config_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        EngageSequence(dataclasses.replace(CFG, **{field: value}))
