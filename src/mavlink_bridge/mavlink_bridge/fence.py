"""The autopilot's own geofence: the search's flight area (and no-fly zones) as a
MAV_MISSION_TYPE_FENCE mission, uploaded, read back and compared.

Plain Python, no ROS. The bridge's guard already keeps every setpoint inside the flight
area; the autopilot's fence is the second line that still holds when the companion
computer fails (a frozen process, a bad setpoint path). The transfer runs the MAVLink
mission protocol over a :class:`MissionLink` (the session provides one):

- upload: MISSION_COUNT(n) -> the autopilot asks MISSION_REQUEST_INT(seq) for each item,
  we answer MISSION_ITEM_INT(seq) -> MISSION_ACK(ACCEPTED);
- download: MISSION_REQUEST_LIST -> MISSION_COUNT(n) -> for each seq MISSION_REQUEST_INT
  -> MISSION_ITEM_INT -> we send MISSION_ACK(ACCEPTED).

Each step is retried on a timeout; a refusal (MISSION_ACK with an error) ends it. The
ceiling is not part of a fence mission: it is a parameter (PX4 ``GF_MAX_VER_DIST``,
ArduPilot ``FENCE_ALT_MAX``), set and read back by the caller.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from pymavlink.dialects.v20 import common as mavlink

INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
MISSION_TYPE = mavlink.MAV_MISSION_TYPE_FENCE
FRAME = mavlink.MAV_FRAME_GLOBAL
# A fence vertex read back may differ by rounding in the autopilot (ArduPilot stores
# degrees * 1e7 as int32 too, PX4 as double): one unit (1 cm) is tolerated.
LATLON_TOLERANCE_E7 = 1


class FenceError(RuntimeError):
    """A fence upload or download failed (the message says at which step and why)."""


@dataclass(frozen=True)
class FenceItem:
    command: int          # INCLUSION | EXCLUSION
    vertex_count: int     # vertices of the polygon this vertex belongs to (param1)
    group: int            # inclusion group (param2), 0 for exclusions
    lat_e7: int
    lon_e7: int

    def describe(self) -> str:
        kind = "inclusion" if self.command == INCLUSION else "exclusion" if self.command == EXCLUSION else str(self.command)
        return f"{kind} vertex ({self.lat_e7 * 1e-7:.7f}, {self.lon_e7 * 1e-7:.7f}) of {self.vertex_count}"


def polygon_items(vertices: Sequence[tuple[int, int]], inclusion: bool, group: int = 0) -> list[FenceItem]:
    """One polygon (lat_e7, lon_e7 vertices, not closed) as fence items."""
    pts = [(int(a), int(b)) for a, b in vertices]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(pts)}")
    for lat, lon in pts:
        if abs(lat) > 900_000_000 or abs(lon) > 1_800_000_000:
            raise ValueError(f"fence vertex ({lat}, {lon}) out of range")
    command = INCLUSION if inclusion else EXCLUSION
    return [FenceItem(command, len(pts), group if inclusion else 0, lat, lon) for lat, lon in pts]


def fence_items(flight_area: Sequence[tuple[int, int]],
                no_fly_zones: Sequence[Sequence[tuple[int, int]]] = ()) -> list[FenceItem]:
    """The flight area as the inclusion polygon, each no-fly zone as an exclusion polygon."""
    items = polygon_items(flight_area, inclusion=True)
    for zone in no_fly_zones:
        items.extend(polygon_items(zone, inclusion=False))
    return items


def compare(expected: Sequence[FenceItem], actual: Sequence[FenceItem]) -> list[str]:
    """Differences between the fence we sent and the one read back ([] = the same)."""
    if len(expected) != len(actual):
        return [f"{len(actual)} fence items read back, {len(expected)} uploaded"]
    out = []
    for seq, (a, b) in enumerate(zip(expected, actual)):
        if (a.command, a.vertex_count) != (b.command, b.vertex_count) or (
            a.command == INCLUSION and a.group != b.group
        ):
            out.append(f"item {seq}: uploaded {a.describe()}, read back {b.describe()}")
        elif abs(a.lat_e7 - b.lat_e7) > LATLON_TOLERANCE_E7 or abs(a.lon_e7 - b.lon_e7) > LATLON_TOLERANCE_E7:
            out.append(f"item {seq}: uploaded {a.describe()}, read back {b.describe()}")
    return out


def validate_items(items: Sequence[FenceItem]) -> None:
    """Raise ValueError unless the items form whole polygons (as an autopilot checks them)."""
    i = 0
    while i < len(items):
        first = items[i]
        n = first.vertex_count
        if first.command not in (INCLUSION, EXCLUSION) or n < 3 or i + n > len(items):
            raise ValueError(f"fence item {i}: not the start of a whole polygon ({first.describe()})")
        for j in range(i, i + n):
            if (items[j].command, items[j].vertex_count) != (first.command, n):
                raise ValueError(f"fence item {j}: polygon of {n} vertices interrupted")
        i += n


def item_from_message(msg) -> FenceItem:
    return FenceItem(int(msg.command), int(round(msg.param1)), int(round(msg.param2)), int(msg.x), int(msg.y))


class MissionLink(Protocol):
    """What a transfer needs from a MAVLink session (the messages of MISSION_TYPE only)."""

    def send_count(self, count: int) -> None: ...
    def send_item(self, seq: int, item: FenceItem) -> None: ...
    def send_request_list(self) -> None: ...
    def send_request(self, seq: int) -> None: ...
    def send_ack(self, result: int) -> None: ...
    def receive(self, timeout: float):  # -> a mission message or None
        ...


def _ack_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name if entry is not None else str(result)


def upload(link: MissionLink, items: Sequence[FenceItem], timeout: float = 1.0, retries: int = 3,
           clock: Callable[[], float] = time.monotonic) -> None:
    """Send the fence; returns when the autopilot acknowledged it, raises FenceError otherwise."""
    validate_items(items)
    tries = 0
    link.send_count(len(items))
    last_sent = -1     # highest item sent
    deadline = clock() + timeout
    while True:
        msg = link.receive(max(0.0, deadline - clock()))
        if msg is None:
            tries += 1
            if tries > retries:
                step = "MISSION_COUNT" if last_sent < 0 else f"item {last_sent}"
                raise FenceError(f"fence upload: no answer after {step} ({retries + 1} tries)")
            if last_sent < 0:
                link.send_count(len(items))
            else:
                link.send_item(last_sent, items[last_sent])
            deadline = clock() + timeout
            continue
        mtype = msg.get_type()
        if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise FenceError(f"fence upload: the autopilot asked for item {seq} of {len(items)}")
            link.send_item(seq, items[seq])
            last_sent = max(last_sent, seq)
            tries = 0
            deadline = clock() + timeout
        elif mtype == "MISSION_ACK":
            if int(msg.type) != mavlink.MAV_MISSION_ACCEPTED:
                raise FenceError(f"fence upload refused: {_ack_name(msg.type)}")
            if last_sent != len(items) - 1:
                raise FenceError(f"fence upload: accepted after {last_sent + 1} of {len(items)} items")
            return


def download(link: MissionLink, timeout: float = 1.0, retries: int = 3,
             clock: Callable[[], float] = time.monotonic) -> list[FenceItem]:
    """Read the autopilot's fence back."""
    count = None
    tries = 0
    link.send_request_list()
    deadline = clock() + timeout
    while count is None:
        msg = link.receive(max(0.0, deadline - clock()))
        if msg is None:
            tries += 1
            if tries > retries:
                raise FenceError(f"fence download: no MISSION_COUNT ({retries + 1} tries)")
            link.send_request_list()
            deadline = clock() + timeout
        elif msg.get_type() == "MISSION_COUNT":
            count = int(msg.count)
        elif msg.get_type() == "MISSION_ACK" and int(msg.type) != mavlink.MAV_MISSION_ACCEPTED:
            raise FenceError(f"fence download refused: {_ack_name(msg.type)}")
    items: list[FenceItem] = []
    while len(items) < count:
        seq = len(items)
        link.send_request(seq)
        deadline = clock() + timeout
        tries = 0
        while True:
            msg = link.receive(max(0.0, deadline - clock()))
            if msg is None:
                tries += 1
                if tries > retries:
                    raise FenceError(f"fence download: no item {seq} of {count} ({retries + 1} tries)")
                link.send_request(seq)
                deadline = clock() + timeout
                continue
            if msg.get_type() == "MISSION_ITEM_INT" and int(msg.seq) == seq:
                items.append(item_from_message(msg))
                break
            if msg.get_type() == "MISSION_ACK" and int(msg.type) != mavlink.MAV_MISSION_ACCEPTED:
                raise FenceError(f"fence download refused at item {seq}: {_ack_name(msg.type)}")
    link.send_ack(mavlink.MAV_MISSION_ACCEPTED)
    return items


def ceiling_above_home(anchor_altitude: float, max_altitude: float, home_altitude: float) -> float | None:
    """The search area's ceiling (metres above the anchor) as metres above home, the
    reference of PX4's GF_MAX_VER_DIST and ArduPilot's FENCE_ALT_MAX; None: no ceiling."""
    if not (math.isfinite(max_altitude) and max_altitude > 0):
        return None
    value = anchor_altitude + max_altitude - home_altitude
    if not value > 0:
        raise ValueError(f"ceiling {max_altitude:g} m above the anchor is {value:g} m above home: "
                         "the home point lies above it")
    return value


def install(session: Any, geo: Any, flight_area: np.ndarray, zones: Sequence[np.ndarray], anchor_altitude: float,
            max_altitude: float, px4: bool) -> tuple[int, float | None]:
    """Upload the flight area and no-fly zones (map ENU polygons, through ``geo``, a
    :class:`mavlink_bridge.frames.GeoFrame`) as the autopilot's fence, read it back, set the
    ceiling parameter (and ArduPilot's FENCE_ENABLE) and read them back; the vertex count and
    the ceiling above home. FenceError (or ValueError) names what failed."""
    def latlon(poly: np.ndarray) -> list[tuple[int, int]]:
        return [geo.enu_to_global_int((float(x), float(y), 0.0))[:2] for x, y in poly]

    items = fence_items(latlon(flight_area), [latlon(z) for z in zones])
    session.upload_fence(items)
    diff = compare(items, session.download_fence())
    if diff:
        raise FenceError("read back differs: " + "; ".join(diff[:3]))
    ceiling = ceiling_above_home(anchor_altitude, max_altitude, session.telemetry().home_altitude)
    if ceiling is not None:
        name = "GF_MAX_VER_DIST" if px4 else "FENCE_ALT_MAX"
        got = session.set_param(name, ceiling)
        if got is None or abs(got - ceiling) > 0.01:
            raise FenceError(f"ceiling {name} = {ceiling:.2f} m: the autopilot reports {got}")
        if not px4 and session.set_param("FENCE_ENABLE", 1, integer=True) != 1:
            raise FenceError("FENCE_ENABLE = 1 not confirmed")
    return len(items), ceiling


class FenceKeeper:
    """Keeps the autopilot's fence equal to the search area: uploads it (in a thread, the
    session's calls block) when the area changed or the last try failed, RETRY apart;
    :attr:`state` says where it stands (``mavlink/status`` autopilot_fence)."""

    RETRY = 5.0  # [s]

    def __init__(self, enabled: bool, on_done: Callable[[str, str], None]) -> None:
        self.enabled = enabled
        self.state = "waiting for the search area" if enabled else "disabled"
        self._on_done = on_done          # (level error | info, text), then the status is published
        self._lock = threading.Lock()
        self._area = None                # (anchor, flight_area, no_fly_zones, max_altitude)
        self._key = None                 # the area the autopilot's fence matches
        self._busy = False
        self._last_try = -math.inf

    def set_area(self, anchor: Any, flight_area: np.ndarray, zones: Sequence[np.ndarray], max_altitude: float) -> None:
        with self._lock:
            self._area = (anchor, flight_area, tuple(zones), float(max_altitude))

    def poll(self, session: Any, geo_frame: Callable[[Any], Any], px4: bool) -> None:
        """Start an upload if one is due (call it periodically)."""
        if not self.enabled or self._busy:
            return
        with self._lock:
            area = self._area
        if area is None or not session.link_up or session.dialect is None:
            return
        if not session.home_known:
            self.state = "waiting for HOME_POSITION (the ceiling is relative to home)"
            return
        key = (area[0], area[1].tobytes(), tuple(z.tobytes() for z in area[2]), area[3])
        now = time.monotonic()
        if key == self._key or now - self._last_try < self.RETRY:
            return
        self._busy, self._last_try = True, now
        threading.Thread(target=self._upload, args=(session, geo_frame(area[0]), area, key, px4),
                         name="mavlink-fence", daemon=True).start()

    def _upload(self, session: Any, geo: Any, area: tuple, key: tuple, px4: bool) -> None:
        anchor, flight_area, zones, max_altitude = area
        try:
            self.state = "uploading"
            count, ceiling = install(session, geo, flight_area, zones, anchor.altitude, max_altitude, px4)
            self._key, self.state = key, "verified"
            level, text = "info", (f"autopilot geofence verified: {count} vertices, ceiling "
                                   f"{'none' if ceiling is None else f'{ceiling:.1f} m above home'}")
        except (FenceError, ValueError) as exc:
            self.state = f"failed: {exc}"
            level, text = "error", f"autopilot geofence upload failed (retried in {self.RETRY:g} s): {exc}"
        finally:
            self._busy = False
        self._on_done(level, text)
