"""One MCAP file being written: `<name>.mcap.part` until finished, then renamed to `<name>.mcap`."""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path

from mcap.writer import CompressionType, Writer

from schemas.base import Message
from schemas.export import json_schema_bytes
from services.recorder.records import Entry

PART_SUFFIX = ".part"
LIBRARY = "dlo-recorder"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class McapFile:
    """Not thread-safe (neither is mcap's Writer): one thread owns it."""

    def __init__(self, final_path: Path, chunk_bytes: int, metadata: dict[str, str]):
        self.final_path = final_path
        self.part_path = final_path.with_name(final_path.name + PART_SUFFIX)
        self._stream = open(self.part_path, "xb")
        self._writer = Writer(self._stream, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(library=LIBRARY)
        self._writer.add_metadata("dlo.recording", metadata)
        self._schemas: dict[type[Message], int] = {}
        self._channels: dict[str, int] = {}
        self._unsynced_bytes = 0
        self.counts: Counter[str] = Counter()
        self.opened_mono_s = time.monotonic()

    def _channel(self, entry: Entry) -> int:
        channel = self._channels.get(entry.topic)
        if channel is None:
            schema = self._schemas.get(entry.model)
            if schema is None:
                schema = self._writer.register_schema(entry.model.schema_id(), "jsonschema", json_schema_bytes(entry.model))
                self._schemas[entry.model] = schema
            metadata = {"key": entry.key, "invalid": "true"} if entry.invalid else {"key": entry.key}
            channel = self._writer.register_channel(entry.topic, "json", schema, metadata)
            self._channels[entry.topic] = channel
        return channel

    def write(self, entry: Entry) -> None:
        self._writer.add_message(self._channel(entry), entry.log_time_ns, entry.data, entry.publish_time_ns,
                                 sequence=entry.sequence)
        self.counts[entry.topic] += 1
        self._unsynced_bytes += len(entry.data)

    @property
    def size_estimate_bytes(self) -> int:
        """Bytes on disk plus the uncompressed bytes not yet flushed (an overestimate)."""
        return self._stream.tell() + self._unsynced_bytes

    @property
    def age_s(self) -> float:
        return time.monotonic() - self.opened_mono_s

    def sync(self) -> None:
        """Close the open chunk, write it out and fsync: a SIGKILL now loses nothing written so far."""
        self._writer.flush()
        os.fsync(self._stream.fileno())
        self._unsynced_bytes = 0

    def finish(self) -> Path:
        """Write the summary, close, rename .mcap.part to .mcap; returns the final path."""
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        os.replace(self.part_path, self.final_path)
        _fsync_dir(self.final_path.parent)
        return self.final_path
