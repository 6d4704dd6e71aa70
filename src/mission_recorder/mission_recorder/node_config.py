"""Parameters of the mcap_recorder node (no rclpy): the output, the topic selection, the
MCAP chunks and the buffers; and what the node makes of them (the filter, the open file)."""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

from sar_common.names import CLOCK as CLOCK_TOPIC
from sar_common.parameters import param

from mission_recorder.mcap_writer import COMPRESSIONS, DEFAULT_ROS_DISTRO, RunWriter
from mission_recorder.selection import TopicFilter
from mission_recorder.stamps import LOG_TIME_SOURCES, NODE_CLOCK, RECORDED_CLOCK


@dataclass(frozen=True)
class RecorderNodeConfig:
    output: str = field(default="", metadata=param(
        "MCAP file; empty: mission_<UTC time>.mcap in the working directory"))
    overwrite: bool = field(default=False, metadata=param("replace the output file if it exists"))
    # An empty list on the command line or in YAML arrives as "not set" (None).
    topics_include: tuple[str, ...] | None = field(default=(".*",), metadata=param(
        "regexes (full match) of topics to record; [''] = all"))
    topics_exclude: tuple[str, ...] | None = field(default=("/parameter_events",), metadata=param(
        "regexes (full match) never recorded"))
    flush_period: float = field(default=1.0, metadata=param(
        "wall seconds between flushes to disk (bounds the loss on a crash)", min_value=0.05, max_value=10.0))
    discovery_period: float = field(default=0.5, metadata=param(
        "wall seconds between topic discovery polls", min_value=0.05, max_value=10.0))
    chunk_size: int = field(default=1048576, metadata=param(
        "MCAP chunk size in bytes (uncompressed)", min_value=4096, max_value=268435456))
    compression: str = field(default="zstd", metadata=param("chunk compression", choices=sorted(COMPRESSIONS)))
    qos_depth: int = field(default=2000, metadata=param(
        "keep-last depth of each recording subscription (samples the recorder may "
        "fall behind by before it loses any)", min_value=1, max_value=100000))
    log_time_from: str = field(default=NODE_CLOCK, metadata=param(
        "receive stamps from the node clock (system time, or simulated under use_sim_time), or from the "
        "latest /clock this recording took (simulated time without a second /clock subscription)",
        choices=sorted(LOG_TIME_SOURCES)))
    pre_clock_buffer_mb: float = field(default=64.0, metadata=param(
        "MB of messages held until the first simulated time", min_value=0.0, max_value=4096.0))
    metadata: str = field(default="", metadata=param(
        "JSON object {record name: {key: string value}} written as MCAP "
        "metadata records at the start ('' = none)"))


def metadata_records(text: str) -> dict[str, dict[str, str]]:
    """The ``metadata`` parameter: a JSON object of records, each a flat object of strings
    ('' = none); ValueError naming the parameter otherwise."""
    if not text:
        return {}
    try:
        records = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"parameter 'metadata' is not JSON: {exc}") from None
    if not isinstance(records, dict) or not all(
            isinstance(v, dict) and all(isinstance(x, str) for x in v.values()) for v in records.values()):
        raise ValueError("parameter 'metadata' must be a JSON object {record: {key: string}}")
    return records


def output_path(output: str, utc: time.struct_time) -> str:
    """The absolute path of the ``output`` parameter; '' = mission_<UTC time>.mcap here."""
    if not output:
        output = time.strftime("mission_%Y%m%d-%H%M%S.mcap", utc)
    return os.path.abspath(os.path.expanduser(output))


def parse_selection(c: RecorderNodeConfig) -> tuple[dict[str, dict[str, str]], TopicFilter]:
    """The ``metadata`` records and the topic filter of ``c``; ValueError naming the bad parameter."""
    records = metadata_records(c.metadata)
    # an empty list on the command line or in YAML arrives as "not set" (None)
    topic_filter = TopicFilter(list(c.topics_include or []), list(c.topics_exclude or []))
    if c.log_time_from == RECORDED_CLOCK and not topic_filter(CLOCK_TOPIC):
        raise ValueError(f"log_time_from '{RECORDED_CLOCK}' needs {CLOCK_TOPIC} in the recording, "
                         "but topics_include / topics_exclude leave it out")
    return records, topic_filter


def open_writer(output: str, c: RecorderNodeConfig, records: dict[str, dict[str, str]]) -> RunWriter:
    """The run's MCAP file at ``output`` (an :func:`output_path`), ``records`` written first."""
    writer = RunWriter(
        output,
        chunk_size=c.chunk_size,
        compression=c.compression,
        overwrite=c.overwrite,
        ros_distro=os.environ.get("ROS_DISTRO", DEFAULT_ROS_DISTRO),
    )
    for name, entries in records.items():
        writer.add_metadata(name, entries)
    return writer


def startup_text(output: str, c: RecorderNodeConfig, sim_time: bool) -> str:
    """The node's first log line: where it records, how often it flushes, which time it stamps."""
    if c.log_time_from == RECORDED_CLOCK:
        clock = f"simulated time from the recorded {CLOCK_TOPIC}"
    else:
        clock = "simulated time" if sim_time else "system time"
    return (f"recording to {output} (flush every {c.flush_period:g} s, {c.compression} chunks of "
            f"{c.chunk_size} B, {clock})")
