"""Read a mission run's MCAP into numpy time series.

This is the report's independent reader: it uses ``rosbags`` (pure Python, no rclpy) and
the ``ros2msg`` schemas the recorder embeds, so a run can be analysed on any machine.
Times are seconds of simulation time taken from header stamps; messages without a
header (``diagnostic_msgs/DiagnosticStatus``) get the sim time of the ``/clock`` sample
recorded at the same log time.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from sar_common import names
from sar_common.frames import yaw_from_quaternion
from sar_common.grid import GridSpec

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
DIAGNOSTIC_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"
_UAV_TOPIC = re.compile(r"^/([A-Za-z_][A-Za-z0-9_]*)/(.+)$")


@dataclass
class Raster:
    """One RasterField: values ``(height, width)``, row 0 south, NaN outside the domain."""

    grid: GridSpec
    values: np.ndarray
    stamp: float
    field_name: str
    units: str
    revision: int

    def domain_mask(self) -> np.ndarray:
        return np.isfinite(self.values)


@dataclass
class Track:
    """Odometry of one UAV in the map frame, sorted by time, one sample per stamp."""

    t: np.ndarray         # (N,) [s]
    position: np.ndarray  # (N, 3) ENU [m]
    yaw: np.ndarray       # (N,) ENU yaw of base_link [rad]

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass
class UavStatusSeries:
    """Per-UAV fields of /search/status over time."""

    t: np.ndarray
    images: np.ndarray
    eta_contribution: np.ndarray
    distance_flown: np.ndarray
    height_above_terrain: np.ndarray
    gsd: np.ndarray


@dataclass
class StatusSeries:
    """/search/status over time (sorted by stamp)."""

    t: np.ndarray
    eta: np.ndarray
    elapsed: np.ndarray
    images_total: np.ndarray
    valid: np.ndarray
    run_id: str
    uavs: dict[str, UavStatusSeries]


@dataclass
class ControllerSeries:
    """/<uav>/controller/status: numeric values per key (NaN where a message lacked it)."""

    t: np.ndarray
    level: np.ndarray
    values: dict[str, np.ndarray]
    last: dict[str, str]  # key/value strings of the last message


@dataclass
class Zone:
    name: str
    polygon: np.ndarray  # (N, 2) ENU [m], not closed
    people: float
    area: float


@dataclass
class AreaData:
    """The last /search/area."""

    flight_area: np.ndarray       # (N, 2)
    no_fly_zones: list[np.ndarray]
    zones: list[Zone]
    max_altitude: float
    min_height_above_terrain: float
    anchor: tuple[float, float, float]  # latitude [deg], longitude [deg], altitude [m]


@dataclass
class RunData:
    """Everything the report needs from one run."""

    path: Path
    uav_ids: list[str]
    tracks: dict[str, Track]
    status: StatusSeries | None
    controllers: dict[str, ControllerSeries]
    terrain: Raster | None
    area: AreaData | None
    coverage: Raster | None
    undetected: Raster | None
    potential: Raster | None
    prior: Raster | None
    clock: np.ndarray                  # /clock samples [s], sorted
    topics: dict[str, str] = field(default_factory=dict)  # topic -> message type
    message_counts: dict[str, int] = field(default_factory=dict)

    @property
    def t_start(self) -> float:
        """Earliest sim time seen in the run (clock, odometry or status) [s]."""
        starts = [s.min() for s in self._time_sources() if s.size]
        return float(min(starts)) if starts else 0.0

    @property
    def t_end(self) -> float:
        ends = [s.max() for s in self._time_sources() if s.size]
        return float(max(ends)) if ends else 0.0

    @property
    def sim_duration(self) -> float:
        return self.t_end - self.t_start

    def _time_sources(self) -> list[np.ndarray]:
        sources = [self.clock] + [tr.t for tr in self.tracks.values()]
        if self.status is not None:
            sources.append(self.status.t)
        return sources


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _natural_key(text: str) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def _raster(msg: Any) -> Raster:
    grid = GridSpec(float(msg.origin.x), float(msg.origin.y), float(msg.resolution), int(msg.width), int(msg.height))
    data = np.asarray(msg.data, dtype=np.float32)
    if data.size != grid.width * grid.height:
        raise ValueError(
            f"RasterField '{msg.field_name}': {data.size} values for a {grid.width} x {grid.height} grid"
        )
    return Raster(
        grid=grid,
        values=data.reshape(grid.shape).astype(float),
        stamp=_stamp(msg.header),
        field_name=str(msg.field_name),
        units=str(msg.units),
        revision=int(msg.revision),
    )


def _polygon(msg: Any) -> np.ndarray:
    return np.array([[p.x, p.y] for p in msg.points], dtype=float).reshape(-1, 2)


def _area(msg: Any) -> AreaData:
    return AreaData(
        flight_area=_polygon(msg.flight_area),
        no_fly_zones=[_polygon(p) for p in msg.no_fly_zones],
        zones=[Zone(str(z.name), _polygon(z.polygon), float(z.people), float(z.area)) for z in msg.zones],
        max_altitude=float(msg.max_altitude),
        min_height_above_terrain=float(msg.min_height_above_terrain),
        anchor=(float(msg.anchor.latitude), float(msg.anchor.longitude), float(msg.anchor.altitude)),
    )


def _yaw(q: Any) -> float:
    return yaw_from_quaternion(float(q.x), float(q.y), float(q.z), float(q.w))


def _last_per_stamp(t: np.ndarray) -> np.ndarray:
    """Indices that sort ``t`` and keep, for repeated stamps, the sample recorded last."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[:-1] = ts[:-1] != ts[1:]
    return order[keep]


def _to_float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def _ensure_types(reader: AnyReader) -> None:
    """Register standard types a connection carried no schema for (custom ones must be embedded)."""
    missing = {c.msgtype for c in reader.connections} - set(reader.typestore.fielddefs)
    if not missing:
        return
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    # Custom types still missing after this are reported by _read() if their topic is needed.
    reader.typestore.register(
        {k: v for k, v in jazzy.fielddefs.items() if k not in reader.typestore.fielddefs}
    )


def load_run(mcap_path: str | Path) -> RunData:
    """Read one run's MCAP (a ``.mcap`` file) into :class:`RunData`.

    Raises FileNotFoundError for a missing file and ValueError for a file that cannot be
    read (e.g. a recording killed before its footer was written: recover it first).
    """
    path = Path(mcap_path)
    if not path.is_file():
        raise FileNotFoundError(f"no MCAP file at {path}")
    try:
        with AnyReader([path]) as reader:
            _ensure_types(reader)
            return _read(reader, path)
    except AnyReaderError as err:
        raise ValueError(
            f"cannot read {path} with rosbags: {err} (a recording cut off before its footer "
            "must be recovered first)"
        ) from err


def _read(reader: AnyReader, path: Path) -> RunData:
    topics = {c.topic: c.msgtype for c in reader.connections}
    counts: dict[str, int] = {}
    for c in reader.connections:
        counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)

    latest_topics = {
        names.TERRAIN_ELEVATION, names.SEARCH_AREA, names.COVERAGE,
        names.UNDETECTED_DENSITY, names.POTENTIAL, names.PRIOR_DENSITY,
    }
    wanted = []
    uav_of: dict[str, tuple[str, str]] = {}  # topic -> (uav, kind)
    for c in reader.connections:
        match = _UAV_TOPIC.match(c.topic)
        if c.topic in latest_topics or c.topic in (names.SEARCH_STATUS, names.CLOCK):
            wanted.append(c)
        elif match and match.group(2) == names.ODOMETRY and c.msgtype == ODOMETRY_TYPE:
            wanted.append(c)
            uav_of[c.topic] = (match.group(1), "odom")
        elif match and match.group(2) == names.CONTROLLER_STATUS and c.msgtype == DIAGNOSTIC_TYPE:
            wanted.append(c)
            uav_of[c.topic] = (match.group(1), "controller")

    missing = sorted({c.msgtype for c in wanted} - set(reader.typestore.fielddefs))
    if missing:
        raise ValueError(f"{path}: no schema for {', '.join(missing)} (the recorder must embed ros2msg schemas)")

    latest_raw: dict[str, tuple[Any, bytes]] = {}
    clock_t: list[float] = []
    clock_log: list[int] = []
    odom: dict[str, list[tuple[float, float, float, float, float, int]]] = {}
    statuses: list[Any] = []
    diag: dict[str, list[tuple[int, Any]]] = {}

    # An empty connection list would mean "every topic" to rosbags.
    for conn, log_time, raw in reader.messages(connections=wanted) if wanted else ():
        topic = conn.topic
        if topic in latest_topics:
            latest_raw[topic] = (conn, raw)  # only the last one is decoded
            continue
        msg = reader.deserialize(raw, conn.msgtype)
        if topic == names.CLOCK:
            clock_t.append(float(msg.clock.sec) + 1e-9 * float(msg.clock.nanosec))
            clock_log.append(int(log_time))
        elif topic == names.SEARCH_STATUS:
            statuses.append(msg)
        else:
            uav, kind = uav_of[topic]
            if kind == "odom":
                p = msg.pose.pose.position
                odom.setdefault(uav, []).append(
                    (_stamp(msg.header), p.x, p.y, p.z, _yaw(msg.pose.pose.orientation), int(log_time))
                )
            else:
                diag.setdefault(uav, []).append((int(log_time), msg))

    if not clock_t:
        # A wall-time run (no /clock, e.g. the MAVLink autopilot): a header stamp of 0 means
        # "not stamped" (published before the node had a time), not a time 1.8e9 s before
        # the others; it would make the run start at 0.
        statuses = [m for m in statuses if _stamp(m.header) > 0.0]
        odom = {uav: kept for uav, rows in odom.items() if (kept := [r for r in rows if r[0] > 0.0])}

    def latest(topic: str) -> Any:
        if topic not in latest_raw:
            return None
        conn, raw = latest_raw[topic]
        return reader.deserialize(raw, conn.msgtype)

    tracks: dict[str, Track] = {}
    odom_pairs: list[tuple[int, float]] = []
    for uav, rows in odom.items():
        arr = np.array(rows, dtype=float)
        keep = _last_per_stamp(arr[:, 0])
        arr = arr[keep]
        tracks[uav] = Track(t=arr[:, 0], position=arr[:, 1:4], yaw=arr[:, 4])
        odom_pairs.extend((int(r[5]), float(r[0])) for r in rows)

    clock = np.array(clock_t, dtype=float)
    # Log time -> sim time, for messages without a header stamp.
    if clock.size:
        pair_log, pair_sim = np.array(clock_log, dtype=float), clock
    elif odom_pairs:
        pairs = np.array(sorted(odom_pairs), dtype=float)
        pair_log, pair_sim = pairs[:, 0], pairs[:, 1]
    else:
        pair_log = pair_sim = np.zeros(0)

    def sim_time(log_ns: np.ndarray) -> np.ndarray:
        if pair_log.size == 0:
            return log_ns * 1e-9
        order = np.argsort(pair_log, kind="stable")
        return np.interp(log_ns, pair_log[order], np.maximum.accumulate(pair_sim[order]))

    controllers: dict[str, ControllerSeries] = {}
    for uav, rows in diag.items():
        t = sim_time(np.array([r[0] for r in rows], dtype=float))
        keys: list[str] = []
        dicts = []
        for _, msg in rows:
            kv = {str(v.key): str(v.value) for v in msg.values}
            dicts.append(kv)
            keys.extend(k for k in kv if k not in keys)
        values = {}
        for key in keys:
            column = np.array([_to_float(d.get(key, "nan")) for d in dicts], dtype=float)
            if np.isfinite(column).any():
                values[key] = column
        controllers[uav] = ControllerSeries(
            t=t, level=np.array([int(m.level) for _, m in rows], dtype=int), values=values, last=dicts[-1]
        )

    status = _status_series(statuses)
    uav_ids = set(tracks) | set(controllers) | (set(status.uavs) if status else set())
    return RunData(
        path=path,
        uav_ids=sorted(uav_ids, key=_natural_key),
        tracks=tracks,
        status=status,
        controllers=controllers,
        terrain=_maybe(latest(names.TERRAIN_ELEVATION), _raster),
        area=_maybe(latest(names.SEARCH_AREA), _area),
        coverage=_maybe(latest(names.COVERAGE), _raster),
        undetected=_maybe(latest(names.UNDETECTED_DENSITY), _raster),
        potential=_maybe(latest(names.POTENTIAL), _raster),
        prior=_maybe(latest(names.PRIOR_DENSITY), _raster),
        clock=np.sort(clock),
        topics=topics,
        message_counts=counts,
    )


def recording_losses(mcap_path: str | Path) -> dict[str, int] | None:
    """Messages the recorder reports it missed, per topic and ``"total"`` (its metadata
    record ``recording_losses``); None for a file without that record (another recorder)."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as handle:
        for record in make_reader(handle).iter_metadata():
            if record.name == "recording_losses":
                return {topic: int(count) for topic, count in record.metadata.items()}
    return None


def mission_events(mcap_path: str | Path) -> list[dict[str, Any]]:
    """The JSON events of ``/mission/events`` (std_msgs/String), in recording order; lines that
    are not JSON objects are skipped."""
    import struct

    from mcap.reader import make_reader

    from sar_mission.link_watch import parse_event

    events = []
    with open(mcap_path, "rb") as handle:
        for _, _, message in make_reader(handle).iter_messages(topics=[names.MISSION_EVENTS]):
            data = message.data  # CDR: 4-byte encapsulation, uint32 length (with the NUL), text
            if len(data) < 8:
                continue
            endian = "<" if data[1] == 1 else ">"
            (length,) = struct.unpack(endian + "I", data[4:8])
            event = parse_event(data[8:8 + length].rstrip(b"\0"))
            if event is not None:
                events.append(event)
    return events


def link_summary(events: list[dict[str, Any]]) -> dict[str, Any]:
    """Gaps of the radio link from the events: the ground's view (``link_watch``: each UAV's
    ``link_lost`` .. ``link_restored``, or open at the end) and the aircraft's
    (``sim_uav``'s ``ground_link_lost`` / ``ground_link_restored``)."""
    gaps: list[dict[str, Any]] = []
    open_since: dict[str, dict[str, Any]] = {}
    onboard = []
    for event in events:
        kind, source = event.get("event"), event.get("source")
        if source == "link_watch" and kind == "link_lost":
            open_since[str(event.get("uav_id"))] = event
        elif source == "link_watch" and kind == "link_restored":
            uav = str(event.get("uav_id"))
            open_since.pop(uav, None)
            gaps.append({"uav_id": uav, "lost_t": event.get("lost_t"), "restored_t": event.get("t"),
                         "gap_sim_s": event.get("gap_sim_s"), "gap_wall_s": event.get("gap_wall_s")})
        elif source == "sim_uav" and kind in ("ground_link_lost", "ground_link_restored"):
            onboard.append({"event": kind, "t": event.get("t")})
    return {"gaps": gaps, "gap_count": len(gaps),
            "open_at_end": [{"uav_id": u, "lost_t": e.get("t")} for u, e in sorted(open_since.items())],
            "onboard_events": onboard}


def metadata_record(mcap_path: str | Path, name: str) -> dict[str, str] | None:
    """The entries of the MCAP metadata record ``name``; None where the file has none."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as handle:
        for record in make_reader(handle).iter_metadata():
            if record.name == name:
                return dict(record.metadata)
    return None


def _maybe(msg: Any, convert) -> Any:
    return None if msg is None else convert(msg)


def _status_series(msgs: list[Any]) -> StatusSeries | None:
    if not msgs:
        return None
    t = np.array([_stamp(m.header) for m in msgs], dtype=float)
    keep = _last_per_stamp(t)
    msgs = [msgs[i] for i in keep]
    t = t[keep]
    uav_ids: list[str] = []
    for m in msgs:
        uav_ids.extend(u.uav_id for u in m.uavs if u.uav_id not in uav_ids)
    uavs: dict[str, UavStatusSeries] = {}
    for uav in uav_ids:
        rows = []
        for m in msgs:
            entry = next((u for u in m.uavs if u.uav_id == uav), None)
            if entry is None:
                rows.append((np.nan,) * 5)
            else:
                rows.append((entry.images, entry.eta_contribution, entry.distance_flown,
                             entry.height_above_terrain, entry.gsd))
        arr = np.array(rows, dtype=float).reshape(-1, 5)
        uavs[uav] = UavStatusSeries(t, arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4])
    return StatusSeries(
        t=t,
        eta=np.array([m.eta for m in msgs], dtype=float),
        elapsed=np.array([m.elapsed for m in msgs], dtype=float),
        images_total=np.array([m.images_total for m in msgs], dtype=float),
        valid=np.array([bool(m.valid) for m in msgs], dtype=bool),
        run_id=str(msgs[-1].run_id),
        uavs=uavs,
    )


# --------------------------------------------------------------------------- detections (Figure 14)
DETECTIONS_TYPE = "sar_interfaces/msg/DetectionArray"
CAPTURE_TYPE = "sar_interfaces/msg/CameraCapture"
POSE_ARRAY_TYPE = "geometry_msgs/msg/PoseArray"


@dataclass
class Capture:
    """One recorded camera capture: where the camera was and what it covered."""
    uav: str
    t: float                     # [s] sim time (header stamp)
    position: np.ndarray         # (3,) ENU optical-frame origin
    quaternion: np.ndarray       # (4,) x, y, z, w of the optical frame in map
    horizontal_fov: float        # [rad]
    vertical_fov: float


@dataclass
class DetectionData:
    """The YOLO detections of every UAV and the people's ground truth of one run."""
    det_t: np.ndarray            # (m,) image stamp of each detection [s]
    det_uav: list[str]           # (m,)
    det_position: np.ndarray     # (m, 3) ENU ground position; NaN rows: not georeferenced
    det_score: np.ndarray        # (m,)
    images: dict[str, int]       # DetectionArray messages (images processed) per UAV
    truth_t: np.ndarray          # (k,) stamps of the ground-truth samples [s]
    truth: list[np.ndarray]      # k arrays (n, 3) of people positions
    captures: list[Capture] = field(default_factory=list)

    @property
    def people(self) -> int:
        return len(self.truth[-1]) if self.truth else 0


def load_detections(mcap_path: str | Path) -> DetectionData | None:
    """``/<uav>/detections``, ``/evaluation/people`` and the captures of a run's MCAP; None
    when the recording holds no DetectionArray message at all."""
    path = Path(mcap_path)
    with AnyReader([path]) as reader:
        _ensure_types(reader)
        det_conns, other = [], []
        for c in reader.connections:
            match = _UAV_TOPIC.match(c.topic)
            if match and match.group(2) == names.DETECTIONS and c.msgtype == DETECTIONS_TYPE:
                det_conns.append(c)
            elif c.topic == names.PEOPLE_GROUND_TRUTH and c.msgtype == POSE_ARRAY_TYPE:
                other.append(c)
            elif match and match.group(2) == names.CAMERA_CAPTURE and c.msgtype == CAPTURE_TYPE:
                other.append(c)
        if not det_conns or sum(int(c.msgcount) for c in det_conns) == 0:
            return None
        missing = sorted({c.msgtype for c in det_conns + other} - set(reader.typestore.fielddefs))
        if missing:
            raise ValueError(f"{path}: no schema for {', '.join(missing)}")
        rows: list[tuple[float, str, float, float, float, float]] = []
        images: dict[str, int] = {}
        truth: dict[float, np.ndarray] = {}
        captures: list[Capture] = []
        seen_images: set[tuple[str, float]] = set()
        for conn, _, raw in reader.messages(connections=det_conns + other):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == DETECTIONS_TYPE:
                uav = str(msg.uav_id) or _UAV_TOPIC.match(conn.topic).group(1)
                t = _stamp(msg.header)
                if (uav, t) in seen_images:  # the same image delivered twice (a repaired sample)
                    continue
                seen_images.add((uav, t))
                images[uav] = images.get(uav, 0) + 1
                for d in msg.detections:
                    p = d.ground_position
                    valid = bool(d.ground_valid) and all(math.isfinite(v) for v in (p.x, p.y, p.z))
                    rows.append((t, uav, p.x if valid else math.nan, p.y if valid else math.nan,
                                 p.z if valid else math.nan, float(d.score)))
            elif conn.msgtype == POSE_ARRAY_TYPE:
                truth[_stamp(msg.header)] = np.array(
                    [[q.position.x, q.position.y, q.position.z] for q in msg.poses], dtype=float).reshape(-1, 3)
            else:
                p, o = msg.camera_pose.position, msg.camera_pose.orientation
                captures.append(Capture(str(msg.uav_id) or _UAV_TOPIC.match(conn.topic).group(1), _stamp(msg.header),
                                        np.array([p.x, p.y, p.z]), np.array([o.x, o.y, o.z, o.w]),
                                        float(msg.horizontal_fov), float(msg.vertical_fov)))
    rows.sort(key=lambda r: (r[0], r[1]))
    arr = np.array([[r[0], r[2], r[3], r[4], r[5]] for r in rows], dtype=float).reshape(-1, 5)
    truth_t = np.array(sorted(truth), dtype=float)
    return DetectionData(
        det_t=arr[:, 0], det_uav=[r[1] for r in rows], det_position=arr[:, 1:4], det_score=arr[:, 4],
        images=images, truth_t=truth_t, truth=[truth[t] for t in truth_t], captures=captures,
    )
