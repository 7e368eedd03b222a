"""`dlo record recover FILE`: rebuild a finished .mcap from a .mcap.part left by a killed recorder.

Every chunk that was flushed (the recorder flushes and fsyncs each second) is copied with its schemas,
channels, metadata and message times; the torn tail is dropped.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from services.recorder.mcap_file import LIBRARY, PART_SUFFIX
from services.recorder.reader import TolerantRecords


@dataclass
class Recovery:
    source: Path
    output: Path
    counts: Counter
    stopped_at: str | None
    """Why reading stopped before a proper end (None: the source was complete)."""


def default_output(source: Path) -> Path:
    if source.name.endswith(".mcap" + PART_SUFFIX):
        return source.with_name(source.name[: -len(PART_SUFFIX)])
    return source.with_name(source.stem + "-recovered.mcap")


def recover(source: Path, output: Path | None = None) -> Recovery:
    """Copy every complete record of `source` into a finished MCAP file at `output` (default: without .part)."""
    output = output or default_output(source)
    if output.exists():
        raise FileExistsError(f"{output} exists; choose another output")
    tmp = output.with_name(output.name + ".recovering")
    counts: Counter[str] = Counter()
    schema_ids: dict[int, int] = {}
    channels: dict[int, tuple[int, str]] = {}
    with open(source, "rb") as src, open(tmp, "wb") as dst:
        writer = Writer(dst, compression=CompressionType.ZSTD)
        writer.start(library=LIBRARY)
        records = TolerantRecords(src)
        for record in records:
            if isinstance(record, Message):
                channel_id, topic = channels[record.channel_id]
                writer.add_message(channel_id, record.log_time, record.data, record.publish_time, record.sequence)
                counts[topic] += 1
            elif isinstance(record, Channel) and record.id not in channels:
                new_id = writer.register_channel(record.topic, record.message_encoding,
                                                 schema_ids.get(record.schema_id, 0), record.metadata)
                channels[record.id] = (new_id, record.topic)
            elif isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, {**record.metadata, "recovered_from": source.name})
        writer.finish()
        dst.flush()
        os.fsync(dst.fileno())
    os.replace(tmp, output)
    return Recovery(source, output, counts, records.error)
