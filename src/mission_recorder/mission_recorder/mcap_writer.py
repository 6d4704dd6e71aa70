"""Writing one run to a ROS 2 MCAP file that rosbag2, rosbags and Foxglove open.

Layout (the MCAP ``ros2`` profile, as rosbag2's MCAP storage writes it): header profile
``ros2``; one schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``,
holding the full ``.msg`` definition (:mod:`mission_recorder.schemas`); one channel per
topic with message encoding ``cdr`` and metadata ``offered_qos_profiles`` (and
``topic_type_hash`` when known); messages are the raw CDR bytes. Chunks are zstd
compressed and indexed; the summary holds schemas, channels, statistics and chunk
indexes.

Crash safety: :meth:`RunWriter.flush` ends the open chunk, writes it and its message
indexes, flushes Python's buffer and fsyncs, so a killed recorder loses only what
arrived since the last flush; ``mcap_recover`` rebuilds the index of such a file.

A metadata record ``rosbag2`` with ``ROS_DISTRO`` only is written first: rosbag2's MCAP
reader (Jazzy) then treats the file as metadata version <= 8 and reads the integer QoS
enums of ``offered_qos_profiles`` (without it, it would expect the version-9 strings).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, IndexType, Writer

from mission_recorder.schemas import MessageDefinitionSource, normalize_type_name

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
QOS_METADATA_KEY = "offered_qos_profiles"
TYPE_HASH_METADATA_KEY = "topic_type_hash"
LIBRARY = "mission_recorder"
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_ROS_DISTRO = "jazzy"

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def open_mcap_writer(stream: BinaryIO, chunk_size: int, compression: str) -> Writer:
    """An indexed, chunked ``mcap`` writer on ``stream`` with our settings (not started)."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression {compression!r} is not one of {sorted(COMPRESSIONS)}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")
    return Writer(
        stream,
        chunk_size=int(chunk_size),
        compression=COMPRESSIONS[compression],
        index_types=IndexType.ALL,
        repeat_channels=True,
        repeat_schemas=True,
        use_chunking=True,
        use_statistics=True,
        use_summary_offsets=True,
        enable_crcs=True,
    )


@dataclass
class ChannelInfo:
    """What the writer knows about one recorded topic."""

    channel_id: int
    topic: str
    type_name: str
    schema_id: int
    message_count: int = 0
    bytes_written: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    metadata: dict[str, str] = field(default_factory=dict)


class RunWriter:
    """One MCAP file of a run: ``add_channel`` per topic, ``write`` per message.

    Not thread-safe: call it from one thread (the recorder's executor is single-threaded).
    The file is created on construction; an existing file is refused unless ``overwrite``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = "zstd",
        definitions: MessageDefinitionSource | None = None,
        overwrite: bool = False,
        fsync: bool = True,
        ros_distro: str = DEFAULT_ROS_DISTRO,
    ) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"output {self.path} is a directory; give a file name such as run.mcap")
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"output {self.path} already exists (set overwrite to replace it)")
        if not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._definitions = definitions or MessageDefinitionSource()
        self._fsync = fsync
        self._stream: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        try:
            self._writer = open_mcap_writer(self._stream, chunk_size, compression)
            self._writer.start(profile=PROFILE, library=LIBRARY)
            if ros_distro:
                self._writer.add_metadata("rosbag2", {"ROS_DISTRO": ros_distro})
        except Exception:
            self._stream.close()
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, ChannelInfo] = {}
        self._closed = False
        self._unflushed = 0
        self.flush()

    # --- registration ---------------------------------------------------------
    def add_schema(self, type_name: str, definition: str | None = None) -> int:
        """Schema id of a type, registering it (its full definition) on first use.

        Raises :class:`~mission_recorder.schemas.SchemaNotFoundError` if no definition is found.
        """
        self._check_open()
        name = normalize_type_name(type_name)
        if name not in self._schemas:
            text = definition if definition is not None else self._definitions.full_text(name)
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding=SCHEMA_ENCODING, data=text.encode("utf-8")
            )
        return self._schemas[name]

    def add_channel(self, topic: str, type_name: str, qos_yaml: str, type_hash: str | None = None) -> int:
        """Register a topic; returns its channel id. A topic is registered once.

        ``qos_yaml`` is the ``offered_qos_profiles`` text (see
        :func:`mission_recorder.selection.offered_qos_yaml`); ``type_hash`` the
        publisher's ``RIHS01_...`` type hash if known.
        """
        self._check_open()
        if not topic.startswith("/"):
            raise ValueError(f"topic {topic!r} must be an absolute name")
        if topic in self._channels:
            known = self._channels[topic]
            if known.type_name != normalize_type_name(type_name):
                raise ValueError(f"{topic} is already recorded with type {known.type_name}, not {type_name}")
            return known.channel_id
        schema_id = self.add_schema(type_name)
        metadata = {QOS_METADATA_KEY: qos_yaml}
        if type_hash:
            metadata[TYPE_HASH_METADATA_KEY] = type_hash
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id, metadata=metadata
        )
        self._channels[topic] = ChannelInfo(
            channel_id, topic, normalize_type_name(type_name), schema_id, metadata=metadata
        )
        return channel_id

    def add_metadata(self, name: str, entries: dict[str, str]) -> None:
        """Write one named metadata record (string keys and values)."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in entries.items()})

    # --- data -----------------------------------------------------------------
    def write(self, topic: str, cdr: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message (raw CDR) to a registered topic."""
        self._check_open()
        info = self._channels.get(topic)
        if info is None:
            raise KeyError(f"topic {topic!r} has no channel: call add_channel first")
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError(f"{topic}: negative log time {log_time_ns} ns")
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        self._writer.add_message(
            channel_id=info.channel_id,
            log_time=log_time_ns,
            data=bytes(cdr),
            publish_time=publish,
            sequence=info.message_count,
        )
        info.message_count += 1
        info.bytes_written += len(cdr)
        if info.first_log_time_ns is None:
            info.first_log_time_ns = log_time_ns
        info.last_log_time_ns = log_time_ns
        self._unflushed += 1

    def flush(self) -> None:
        """End the open chunk, write it with its index, and push it to disk."""
        self._check_open()
        self._writer.flush()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._unflushed = 0

    def close(self) -> None:
        """Write the summary (schemas, channels, statistics, chunk indexes) and footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._stream.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
        finally:
            self._stream.close()

    # --- state ----------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def unflushed_messages(self) -> int:
        """Messages written since the last flush (lost if the process dies now)."""
        return self._unflushed

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        """Registered topics (name -> info), in registration order."""
        return dict(self._channels)

    def message_counts(self) -> dict[str, int]:
        return {topic: info.message_count for topic, info in self._channels.items()}

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path} is closed")

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
