"""``mcap_recover``: rebuild a complete, indexed MCAP from one left by a crashed recording.

A recorder killed with SIGKILL (or a power cut) leaves no summary or footer, and
readers that seek to the footer refuse the file. Read front to back with the ``mcap``
stream reader, every complete chunk is still there: this copies its schemas, channels,
metadata, attachments and messages (times, sequence numbers and bytes unchanged) into
a new file with summary, statistics and indexes, and stops at the first unreadable
record (the truncated tail). A chunk whose CRC does not match is skipped and counted.

Usage: ``mcap_recover broken.mcap [-o fixed.mcap]`` (default ``broken.recovered.mcap``).
"""
from __future__ import annotations

import argparse
import struct
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from mission_recorder.mcap_writer import DEFAULT_CHUNK_SIZE, open_mcap_writer

LIBRARY = "mission_recorder/mcap_recover"


class RecoveryError(RuntimeError):
    """The input cannot be recovered at all (not an MCAP file, no header)."""


@dataclass
class RecoveryReport:
    """What a recovery found and wrote."""

    source: Path
    output: Path
    profile: str = ""
    messages_per_topic: Counter[str] = field(default_factory=Counter)
    schemas: int = 0
    channels: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    orphan_messages: int = 0
    metadata_records: int = 0
    attachments: int = 0
    start_time_ns: int | None = None
    end_time_ns: int | None = None
    complete: bool = False  # the source had its footer: nothing was lost
    stopped_at_offset: int | None = None
    stop_reason: str = ""

    @property
    def message_count(self) -> int:
        return sum(self.messages_per_topic.values())

    def summary(self) -> str:
        lines = [f"recovered {self.message_count} messages from {self.source} into {self.output}"]
        if self.complete:
            lines.append("source was complete (footer present)")
        else:
            lines.append(f"source stops at byte {self.stopped_at_offset}: {self.stop_reason}")
        lines.append(
            f"chunks: {self.chunks} read, {self.bad_chunks} skipped (damaged); "
            f"schemas: {self.schemas}; channels: {self.channels}"
        )
        if self.start_time_ns is not None and self.end_time_ns is not None:
            lines.append(
                f"time range: {self.start_time_ns * 1e-9:.9f} .. {self.end_time_ns * 1e-9:.9f} s "
                f"({(self.end_time_ns - self.start_time_ns) * 1e-9:.3f} s)"
            )
        for topic in sorted(self.messages_per_topic):
            lines.append(f"  {topic}: {self.messages_per_topic[topic]}")
        if self.orphan_messages:
            lines.append(f"dropped {self.orphan_messages} messages of channels with no channel record")
        return "\n".join(lines)


def recover(
    source: str | Path,
    output: str | Path,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    compression: str = "zstd",
    overwrite: bool = False,
) -> RecoveryReport:
    """Copy every readable record of ``source`` into a complete MCAP at ``output``."""
    source, output = Path(source), Path(output)
    if not source.is_file():
        raise RecoveryError(f"{source} is not a file")
    if output.resolve() == source.resolve():
        raise RecoveryError("output must differ from the input file")
    if output.exists() and not overwrite:
        raise RecoveryError(f"{output} already exists (use --force to replace it)")
    report = RecoveryReport(source, output)

    file_size = source.stat().st_size
    with open(source, "rb") as src:
        try:
            reader = StreamReader(src, emit_chunks=True, validate_crcs=False)
            records = reader.records
            first = next(records)
        except (McapError, struct.error, StopIteration, ValueError) as exc:
            raise RecoveryError(f"{source} is not an MCAP file or has no readable header: {exc}") from exc
        if not isinstance(first, Header):
            raise RecoveryError(f"{source}: first record is {type(first).__name__}, not a header")
        report.profile = first.profile

        tmp = output.with_name(output.name + ".partial")
        with open(tmp, "wb") as dst:
            writer = open_mcap_writer(dst, chunk_size, compression)
            writer.start(profile=first.profile, library=LIBRARY)
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            channel_topics: dict[int, str] = {}
            pending_schemas: dict[int, Schema] = {}
            in_summary = False

            def add_schema(schema: Schema) -> None:
                if schema.id in schema_ids or schema.id == 0:
                    return
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                report.schemas += 1

            def add_channel(channel: Channel) -> None:
                if channel.id in channel_ids:
                    return
                schema_id = 0
                if channel.schema_id != 0:
                    if channel.schema_id not in schema_ids and channel.schema_id in pending_schemas:
                        add_schema(pending_schemas[channel.schema_id])
                    schema_id = schema_ids.get(channel.schema_id, 0)
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )
                channel_topics[channel.id] = channel.topic
                report.channels += 1

            def add_message(message: Message) -> None:
                new_id = channel_ids.get(message.channel_id)
                if new_id is None:
                    report.orphan_messages += 1
                    return
                writer.add_message(
                    channel_id=new_id,
                    log_time=message.log_time,
                    data=message.data,
                    publish_time=message.publish_time,
                    sequence=message.sequence,
                )
                report.messages_per_topic[channel_topics[message.channel_id]] += 1
                t = message.log_time
                report.start_time_ns = t if report.start_time_ns is None else min(report.start_time_ns, t)
                report.end_time_ns = t if report.end_time_ns is None else max(report.end_time_ns, t)

            while True:
                offset = src.tell()
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as exc:  # noqa: BLE001 - any parse failure marks the damaged tail
                    report.stopped_at_offset = offset
                    if offset >= file_size:
                        report.stop_reason = "the file ends before its footer (the recording was not closed)"
                    elif isinstance(exc, EndOfFile):
                        report.stop_reason = f"the last {file_size - offset} bytes hold an incomplete record"
                    else:
                        report.stop_reason = f"unreadable record ({type(exc).__name__}: {exc})"
                    break
                if isinstance(record, Footer):
                    report.complete = True
                    break
                if isinstance(record, DataEnd):
                    in_summary = True  # what follows repeats the data section
                    continue
                if isinstance(record, Schema):
                    pending_schemas.setdefault(record.id, record)
                    if not in_summary:
                        add_schema(record)
                elif isinstance(record, Channel):
                    add_channel(record)
                elif isinstance(record, Chunk) and not in_summary:
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # noqa: BLE001 - bad CRC or undecodable data
                        if src.tell() >= file_size:  # cut short by the end of the file
                            report.stopped_at_offset = offset
                            report.stop_reason = f"incomplete chunk at the end of the file ({type(exc).__name__})"
                            break
                        report.bad_chunks += 1  # damaged in the middle: skip it, read on
                        continue
                    report.chunks += 1
                    for item in inner:
                        if isinstance(item, Schema):
                            pending_schemas.setdefault(item.id, item)
                            add_schema(item)
                        elif isinstance(item, Channel):
                            add_channel(item)
                        elif isinstance(item, Message):
                            add_message(item)
                elif isinstance(record, Message) and not in_summary:
                    add_message(record)
                elif isinstance(record, Metadata) and not in_summary:
                    writer.add_metadata(record.name, dict(record.metadata))
                    report.metadata_records += 1
                elif isinstance(record, Attachment) and not in_summary:
                    writer.add_attachment(
                        record.create_time, record.log_time, record.name, record.media_type, record.data
                    )
                    report.attachments += 1
                # indexes, statistics and summary offsets are rebuilt by the writer
            if not report.complete and report.stopped_at_offset is None:
                report.stopped_at_offset = src.tell()
                report.stop_reason = "end of file before the footer"
            writer.finish()
        tmp.replace(output)
    return report


def default_output(source: Path) -> Path:
    return source.with_name(f"{source.stem}.recovered.mcap")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mcap_recover",
        description="Rebuild a complete, indexed MCAP file from one left by a crashed recording.",
    )
    parser.add_argument("input", type=Path, help="the damaged .mcap file")
    parser.add_argument("-o", "--output", type=Path, help="where to write (default: <input>.recovered.mcap)")
    parser.add_argument("-f", "--force", action="store_true", help="replace the output if it exists")
    parser.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, help="chunk size in bytes")
    parser.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    args = parser.parse_args(list(argv) if argv is not None else None)
    output = args.output or default_output(args.input)
    try:
        report = recover(
            args.input, output, chunk_size=args.chunk_size, compression=args.compression, overwrite=args.force
        )
    except (RecoveryError, OSError, ValueError) as exc:
        print(f"mcap_recover: {exc}", file=sys.stderr)
        return 1
    print(report.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
