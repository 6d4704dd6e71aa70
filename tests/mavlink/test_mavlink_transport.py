"""The session over TCP and over a serial line (a pseudo-terminal whose other end is
relayed to the simulator's UDP port, like a telemetry radio)."""
import os
import select
import socket
import threading

import pytest
from mavlink_testlib import HOST

from mavlink_bridge.link import open_connection
from sim_uav.px4_sim import VehicleSim


def test_tcp_client(session_factory):
    sim = VehicleSim([f"tcpin:{HOST}:14615"], telemetry_rate=25.0).start()
    try:
        s = session_factory(f"tcp:{HOST}:14615", command_timeout=0.3)
        assert s.wait_for_heartbeat(5.0), s.events
        assert s.arm().accepted and sim.armed
        assert s.telemetry().latitude is not None
        s.close()  # before the server goes: pymavlink's TCP client would try to reconnect
    finally:
        sim.stop()


class PtyRadio:
    """Bytes between a pseudo-terminal (the 'serial port') and a UDP socket."""

    def __init__(self, udp_port: int):
        self.master, slave = os.openpty()
        self.device = os.ttyname(slave)
        self._slave = slave
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((HOST, udp_port))
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            if self.master in ready:
                data = os.read(self.master, 4096)
                self.bytes += len(data)
                self.sock.send(data)
            if self.sock in ready:
                try:
                    data = self.sock.recv(4096)
                except ConnectionRefusedError:
                    continue
                self.bytes += len(data)
                os.write(self.master, data)

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
        os.close(self.master)
        os.close(self._slave)


def test_serial_line(sim_factory, session_factory):
    sim = sim_factory(14616)
    radio = PtyRadio(14616)
    try:
        s = session_factory(f"serial:{radio.device}:57600", command_timeout=0.3)
        assert s.wait_for_heartbeat(5.0), s.events
        assert s.arm().accepted and sim.armed
        assert radio.bytes > 0
    finally:
        radio.close()


def test_bad_urls_are_refused_clearly():
    with pytest.raises(ValueError, match="unsupported MAVLink URL"):
        open_connection("http://example.org", 1, 191)
    with pytest.raises(ValueError, match="baud rate"):
        open_connection("serial:/dev/ttyUSB0:fast", 1, 191)
