"""Pre-arm checks (preflight.py) and the OFFBOARD retry policy (offboard_policy.py) on
their own, the failsafe parameters read back from the simulator, and the session against
a peer that denies OFFBOARD: bounded requests with back-off, then it gives up."""
import pytest
from mavlink_testlib import FAST, HOST, Streamer, wait_until
from wait_testlib import stays_false
from scripted_px4 import ScriptedPX4

from mavlink_bridge import preflight
from mavlink_bridge.offboard_policy import OffboardAttempts, RetryPolicy
from mavlink_bridge.link import mavlink

LIMITS = preflight.PreflightLimits(max_failsafe_delay=5.0, ardupilot_refresh=1.0, source_system=1)
GPS_OK = (preflight.SENSOR_GPS | preflight.SENSOR_PREARM_CHECK,) * 3


def _inputs(**kw):
    base = dict(dialect="px4", home_known=True, gps_fix_type=3, satellites=12, sensors=GPS_OK, guard_ready=True,
                autopilot_fence="verified", params={"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "GF_ACTION": 2})
    base.update(kw)
    return preflight.PreflightInputs(**base)


def test_preflight_rules():
    assert preflight.check(_inputs(), LIMITS) == []
    cases = [
        (dict(home_known=False), "home position unknown"),
        (dict(gps_fix_type=None), "no GPS_RAW_INT"),
        (dict(gps_fix_type=2), "need a 3D fix"),
        (dict(sensors=None), "no SYS_STATUS"),
        (dict(sensors=(preflight.SENSOR_GPS, preflight.SENSOR_GPS, 0)), "GPS not present, enabled and healthy"),
        (dict(sensors=(0x10000020, 0x10000020, 0x20)), "own pre-arm checks fail"),
        (dict(guard_ready=False), "geofence not loaded"),
        (dict(autopilot_fence="failed: no answer"), "autopilot geofence not verified: failed"),
        (dict(params={"COM_OF_LOSS_T": 30.0, "COM_OBL_RC_ACT": 5, "GF_ACTION": 2}), "COM_OF_LOSS_T = 30 s"),
        (dict(params={"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 6, "GF_ACTION": 2}), "COM_OBL_RC_ACT = 6"),
        (dict(params={"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "GF_ACTION": 1}), "GF_ACTION = 1"),
        (dict(params={"COM_OF_LOSS_T": None, "COM_OBL_RC_ACT": 5, "GF_ACTION": 2}), "COM_OF_LOSS_T could not be read"),
    ]
    for change, text in cases:
        reasons = preflight.check(_inputs(**change), LIMITS)
        assert len(reasons) == 1 and text in reasons[0], (change, reasons)


def test_preflight_ardupilot_rules():
    ok = {"FS_GCS_ENABLE": 1, "GUID_TIMEOUT": 3.0, "SYSID_MYGCS": 1, "FENCE_ACTION": 1}
    assert preflight.check(_inputs(dialect="ardupilot", params=ok), LIMITS) == []
    for change, text in [({"FS_GCS_ENABLE": 0}, "GCS failsafe is off"), ({"SYSID_MYGCS": 255}, "SYSID_MYGCS = 255"),
                         ({"GUID_TIMEOUT": 0.5}, "not above the bridge's re-send period"),
                         ({"GUID_TIMEOUT": 8.0}, "GUIDED must stop within 5 s"), ({"FENCE_ACTION": 0}, "only reported")]:
        reasons = preflight.check(_inputs(dialect="ardupilot", params={**ok, **change}), LIMITS)
        assert len(reasons) == 1 and text in reasons[0], (change, reasons)
    assert preflight.params_to_read("ardupilot", False) == ("FS_GCS_ENABLE", "GUID_TIMEOUT", "SYSID_MYGCS")


def test_retry_policy():
    policy = RetryPolicy(max_attempts=4, initial_delay=0.5, factor=2.0, max_delay=1.5, deadline=100.0)
    a = OffboardAttempts(policy)
    assert [a.refused(t, "DENIED") for t in (0.0, 1.0, 2.0)] == [0.5, 1.0, 1.5]
    assert a.refused(3.0, "DENIED") is None and a.gave_up and "4 time(s), last: DENIED" in a.verdict()
    b = OffboardAttempts(RetryPolicy(max_attempts=10, initial_delay=1.0, max_delay=4.0, deadline=5.0))
    assert b.refused(0.0, "x") == 1.0 and b.refused(4.5, "x") == pytest.approx(0.5)  # capped by the deadline
    assert b.refused(5.0, "x") is None
    with pytest.raises(ValueError):
        RetryPolicy(max_attempts=0).validate()


def test_failsafe_params_read_back_from_the_simulator(sim_factory, session_factory):
    sim = sim_factory(14663, heartbeat_rate=5.0, params={"COM_OF_LOSS_T": 0.8, "COM_OBL_RC_ACT": 3})
    s = session_factory(f"udpout:{HOST}:14663", **FAST)
    assert s.wait_for_heartbeat(3.0)
    params = s.read_params(["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "GF_ACTION", "NO_SUCH_PARAM"], timeout=0.3, retries=1)
    assert params == {"COM_OF_LOSS_T": pytest.approx(0.8), "COM_OBL_RC_ACT": 3.0, "GF_ACTION": 2.0,
                      "NO_SUCH_PARAM": None}
    sim.set_param("COM_OBL_RC_ACT", 7)
    reasons = preflight.failsafe_problems("px4", s.read_params(preflight.params_to_read("px4", True)), LIMITS)
    assert len(reasons) == 1 and "COM_OBL_RC_ACT = 7" in reasons[0]


def test_session_gives_up_on_a_denying_autopilot(session_factory):
    peer = ScriptedPX4(14664, deny_offboard=True, armed_in_air=10.0)
    try:
        s = session_factory(f"udpout:{HOST}:14664", **{**FAST, "offboard_attempts": 3, "offboard_backoff": 0.2,
                                                       "engage_timeout": 20.0, "offboard_warmup": 0.2})
        assert s.wait_for_heartbeat(3.0)
        with Streamer(s, rate=10.0):
            s.engage()
            assert wait_until(lambda: bool(s.control_error), 10.0), s.events
            assert "refused offboard 3 time(s)" in s.control_error and "DENIED" in s.control_error
            assert not s.want_control and s.suspended_reason == s.control_error
            n = len(peer.requests(mavlink.MAV_CMD_DO_SET_MODE, main_mode=6))
            assert n == 3
            assert stays_false(lambda: len(peer.requests(mavlink.MAV_CMD_DO_SET_MODE, main_mode=6)) > n, 2.0)
            # the events come through their own thread (event_dispatch), in order: "gave up" last
            gave_up = lambda: any(lv == "error" and "gave up" in tx for lv, tx in s.events)  # noqa: E731
            assert wait_until(gave_up, 10.0), s.events
            assert sum(lv == "warn" and "entering offboard refused" in tx for lv, tx in s.events) == 2
            peer.deny_offboard = False        # the operator fixed it and engages again
            assert s.start_offboard(timeout=5.0) and not s.control_error
    finally:
        peer.close()
