"""The MAVLink transport, with no ROS in it: pymavlink in MAVLink 2, connection URLs,
signing, waiting for input, and the relay to a GCS beside the bridge.

Signing. With a key everything sent is signed and every packet that is unsigned or
wrongly signed is rejected (the ``allow_unsigned_callback`` always says no); the two are
told apart (:class:`SignedLink`): a wrong key is a configuration error or an attack.

GCS beside the bridge (:class:`GcsRelay`): every packet from the autopilot is forwarded
unchanged to a second MAVLink endpoint (QGroundControl, MAVProxy), and every packet from
there to the autopilot, except those addressed to the bridge itself.
"""
from __future__ import annotations

import os
import select
import time
from pathlib import Path
from typing import Callable, Iterable

# MAVLink 2 from the first byte: signing needs it, and pymavlink's automatic v1 -> v2
# switch re-creates its parser and would drop the signing state.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # imported earlier without MAVLINK20
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

READ_BURST = 500  # messages read per connection and loop: the loop still runs its timers


def load_signing_key(path: str | os.PathLike) -> bytes:
    """A MAVLink 2 signing key: a file with 32 raw bytes or 64 hex digits.

    (MAVProxy's ``signing setup <passphrase>`` uses sha256(passphrase): write its hex
    digest to the file to share a key with it.)
    """
    data = Path(path).read_bytes()
    text = data.strip()
    try:
        if len(text) == 64:
            key = bytes.fromhex(text.decode("ascii"))
            return key
    except (UnicodeDecodeError, ValueError):
        pass
    if len(data) == 32:
        return data
    raise ValueError(
        f"signing key file {path}: expected 32 raw bytes or 64 hex digits, got {len(data)} bytes"
    )


def check_url(url: str, baud: int = 57600) -> tuple[str, int]:
    """(pymavlink device, baud) of a connection URL; ValueError with the accepted forms."""
    if not isinstance(url, str) or not url:
        raise ValueError("empty MAVLink connection URL")
    device = url
    if url.startswith("serial:"):
        rest = url[len("serial:"):]
        if ":" in rest:
            rest, baud_text = rest.rsplit(":", 1)
            if not baud_text.isdigit():
                raise ValueError(f"serial URL {url!r}: baud rate {baud_text!r} is not a number")
            baud = int(baud_text)
        device = rest
    elif not (url.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "/dev/", "COM"))):
        raise ValueError(
            f"unsupported MAVLink URL {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, "
            "tcp:HOST:PORT, tcpin:HOST:PORT or serial:/dev/DEVICE:BAUD"
        )
    return device, baud


def open_connection(url: str, source_system: int, source_component: int, baud: int = 57600):
    """A pymavlink connection from a URL: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT``,
    ``tcp:HOST:PORT`` (client, reconnecting), ``tcpin:HOST:PORT``, or a serial device
    ``serial:/dev/ttyACM0:921600`` / ``/dev/ttyUSB0`` (with ``baud``)."""
    device, baud = check_url(url, baud)
    return mavutil.mavlink_connection(
        device,
        baud=baud,
        source_system=source_system,
        source_component=source_component,
        autoreconnect=device.startswith("tcp:"),
        robust_parsing=True,
    )


def wait_readable(connections: Iterable, timeout: float) -> None:
    """Sleep until one of the connections has input or ``timeout`` passed (a plain sleep
    for connections without a file descriptor)."""
    fds = [fd for fd in (getattr(c, "fd", None) for c in connections if c is not None)
           if fd is not None and fd >= 0]
    try:
        if fds:
            select.select(fds, [], [], max(timeout, 0.0))
        else:
            time.sleep(max(timeout, 0.001))
    except (OSError, ValueError):
        time.sleep(max(timeout, 0.001))


# (kind, message id): kind "badsig" (a signature that did not verify) or "unsigned"
RejectCallback = Callable[[str, int], None]


class SignedLink:
    """MAVLink 2 signing on a connection: signs what it sends and rejects every packet
    whose signature does not verify, reporting each as ``badsig`` or ``unsigned``."""

    def __init__(self, connection, key: bytes, on_reject: RejectCallback) -> None:
        if len(key) != 32:
            raise ValueError("signing_key must be 32 bytes")
        self._conn = connection
        self._on_reject = on_reject
        self._badsig_seen = 0
        connection.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._reject)

    def _reject(self, mav, msg_id: int) -> bool:
        """pymavlink calls this for every packet whose signature did not verify: unsigned
        ones and (after counting them in badsig_count) wrongly signed ones."""
        bad = mav.signing.badsig_count
        if bad > self._badsig_seen:
            self._badsig_seen = bad
            self._on_reject("badsig", msg_id)
        else:
            self._on_reject("unsigned", msg_id)
        return False


def signing_counters(connection) -> dict[str, int]:
    """pymavlink's signing counters: good and bad signatures, packets rejected (unsigned
    or badly signed), unsigned accepted (0 with :class:`SignedLink`: it accepts none)."""
    s = connection.mav.signing
    return {
        "goodsig": s.goodsig_count, "badsig": s.badsig_count,
        "rejected": s.reject_count, "unsigned_accepted": s.unsigned_count,
    }


class GcsRelay:
    """A second MAVLink endpoint for a GCS: the autopilot's packets go there unchanged,
    and its packets go to the autopilot, except those addressed to us."""

    def __init__(self, url: str, source_system: int, source_component: int) -> None:
        self.connection = open_connection(url, source_system, source_component)
        self._me = (source_system, source_component)
        self.to_gcs_count = 0
        self.to_autopilot_count = 0

    def to_gcs(self, msg) -> None:
        """Forward one packet of the autopilot (BAD_DATA is not a packet)."""
        if msg.get_type() == "BAD_DATA":
            return
        try:
            self.connection.write(bytes(msg.get_msgbuf()))
            self.to_gcs_count += 1
        except OSError:
            pass

    def from_gcs(self, write_to_autopilot: Callable[[bytes], None]) -> None:
        """Forward what the GCS sent since the last call; ``write_to_autopilot`` may
        raise OSError (the packet is then lost, as on the air)."""
        for _ in range(READ_BURST):
            try:
                msg = self.connection.recv_msg()
            except (OSError, mavutil.mavlink.MAVError):
                break
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            target = (getattr(msg, "target_system", None), getattr(msg, "target_component", None))
            if target == self._me:
                continue
            try:
                write_to_autopilot(bytes(msg.get_msgbuf()))
                self.to_autopilot_count += 1
            except OSError:
                pass

    def close(self) -> None:
        try:
            self.connection.close()
        except (OSError, AttributeError):
            pass
