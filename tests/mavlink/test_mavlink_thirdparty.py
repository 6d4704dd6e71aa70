"""Third-party MAVLink software against the project's simulator and protocol layer:
MAVSDK 4.x (the native binding from PyPI) connects to the simulator, reads its position
and arms it; MAVProxy routes between the bridge's session and the simulator, including a
router outage (link loss) and its recovery."""
import math
import shutil
import signal
import subprocess
import sys
import threading

import pytest
from mavlink_testlib import HOST, home_known, wait_until

from mavlink_bridge.dialect import Mode



def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_mavsdk_reads_position_arms_and_starts_offboard_on_the_simulator(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    home = (45.2368, 14.2031, 312.0)
    log = open(tmp_path / "sim.log", "w")
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim_uav.px4_sim", "--listen", f"udpout:{HOST}:14640",
         "--home", *map(str, home), "--duration", "60"],
        stdout=log, stderr=subprocess.STDOUT)
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert m.add_any_connection(f"udpin://{HOST}:14640") == 0  # ConnectionResult.SUCCESS
        system = m.first_autopilot(10.0)
        assert system is not None, (tmp_path / "sim.log").read_text()
        telemetry, action = Telemetry(system), Action(system)
        assert wait_until(lambda: math.isfinite(telemetry.position().latitude_deg), 5.0)
        pos = telemetry.position()
        assert pos.latitude_deg == pytest.approx(home[0], abs=1e-6)
        assert pos.longitude_deg == pytest.approx(home[1], abs=1e-6)
        assert pos.absolute_altitude_m == pytest.approx(home[2], abs=0.01)
        assert wait_until(lambda: math.isfinite(telemetry.home().latitude_deg), 5.0)
        assert telemetry.home().absolute_altitude_m == pytest.approx(home[2], abs=0.01)
        assert telemetry.flight_mode() == FlightMode.HOLD
        assert not telemetry.armed()
        assert wait_until(lambda: telemetry.health().is_armable, 5.0)   # SYS_STATUS pre-arm bit
        action.arm()  # raises ActionError unless the COMMAND_ACK says ACCEPTED
        assert wait_until(telemetry.armed, 3.0)
        action.takeoff()
        assert wait_until(lambda: telemetry.position().relative_altitude_m > 2.0, 6.0)
        assert telemetry.flight_mode() in (FlightMode.TAKEOFF, FlightMode.HOLD)
        # MAVSDK's usual offboard start: one setpoint, start(), then it streams (as PX4 takes it)
        offboard = Offboard(system)
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 90.0))
        offboard.start()  # raises OffboardError unless the autopilot accepted OFFBOARD
        assert wait_until(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 3.0)
        assert wait_until(lambda: telemetry.velocity_ned().east_m_s > 0.7, 5.0)
        offboard.stop()
    finally:
        m.destroy()
        _stop(sim)
        log.close()
    assert sim.returncode == 0, (tmp_path / "sim.log").read_text()
    assert "armed True" in (tmp_path / "sim.log").read_text()


def _mavproxy(tmp_path, master_port, out_port, n):
    exe = shutil.which("mavproxy.py")
    assert exe, "pip install --no-deps mavproxy==1.8.75 pyserial==3.5"
    log = open(tmp_path / f"mavproxy{n}.log", "w")
    return subprocess.Popen(
        [sys.executable, exe, f"--master=udpout:{HOST}:{master_port}", f"--out=udpout:{HOST}:{out_port}",
         "--daemon", "--non-interactive", "--no-state", "--default-modules=", "--mav20"],
        stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)


def test_mavproxy_routes_bridge_and_simulator(tmp_path, sim_factory, session_factory):
    sim = sim_factory(14645, heartbeat_rate=5.0, params={"COM_OF_LOSS_T": 0.5})
    router = _mavproxy(tmp_path, 14645, 14646, 1)
    try:
        s = session_factory(f"udpin:{HOST}:14646", heartbeat_period=0.2, heartbeat_timeout=1.0,
                            command_timeout=0.5, setpoint_timeout=0.3, recovery_policy="hold")
        assert s.wait_for_heartbeat(15.0), (tmp_path / "mavproxy1.log").read_text()
        assert s.arm().accepted and sim.armed
        assert wait_until(lambda: home_known(s), 3.0)  # take-off is refused until home is known
        assert s.takeoff(4.0).accepted
        assert wait_until(lambda: (s.telemetry().relative_altitude or 0) > 3.8, 8.0)
        stop = threading.Event()

        def stream():
            while not stop.is_set():
                s.set_velocity_target((0.0, 1.5, 0.0), 0.0)  # east
                stop.wait(0.1)

        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        try:
            assert s.start_offboard(timeout=6.0), s.events
            assert sim.mode_name == "OFFBOARD"
            assert wait_until(lambda: sim.state.vx > 1.2, 3.0)
            # Router outage: both directions are cut at once.
            _stop(router)
            assert wait_until(lambda: not s.link_up, 3.0)
            assert wait_until(lambda: sim.mode_name == "AUTO.LOITER", 2.0)  # the autopilot's failsafe
            router = _mavproxy(tmp_path, 14645, 14646, 2)
            assert wait_until(lambda: s.link_up, 15.0), (tmp_path / "mavproxy2.log").read_text()
            # policy hold: the session commands hold and leaves the aircraft to the operator
            assert wait_until(lambda: bool(s.suspended_reason), 3.0)
            assert s.telemetry().mode is Mode.HOLD and sim.mode_name == "AUTO.LOITER"
            assert s.stats["link_losses"] == 1 and s.stats["link_recoveries"] == 1
        finally:
            stop.set()
            streamer.join(2.0)
    finally:
        _stop(router)
