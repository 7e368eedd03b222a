"""Read recordings back: finished `.mcap` files, `.mcap.part` files cut off by a crash, or a directory.

    for topic, log_time_ns, message in read_messages("runs/rec"):
        ...                                     # message: the decoded JSON (a dict)
    message_counts("runs/rec/dlo-...-000.mcap")  # Counter {topic: messages}

Files are read as a stream, so a file without its summary (killed recorder) reads up to the last complete
chunk; pass `problems={}` to learn, per file, why reading stopped before its end. Invalid payloads are on
topics `invalid/<key>` (see services.recorder.records).

A message the recorder got twice (live, and again from its publisher's history when the recorder
discovered the publisher late or recovered after a gap) is read once: the same topic and the same bytes,
`stamp_ns` included, within DUPLICATE_WINDOW_NS of log time.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter, deque
from pathlib import Path
from typing import IO, Iterator, NamedTuple

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC


DUPLICATE_WINDOW_NS = 60_000_000_000
"""A history copy arrives within seconds of the original; this bounds the memory the check needs."""


class Recorded(NamedTuple):
    topic: str
    log_time_ns: int
    message: dict


class TolerantRecords:
    """The records of an MCAP stream, up to the first one that is cut off or corrupt (then `error` says why)."""

    def __init__(self, stream: IO[bytes]):
        self._stream = stream
        self.error: str | None = None

    def __iter__(self):
        try:
            yield from StreamReader(self._stream, validate_crcs=True).records
        except Exception as e:  # noqa: BLE001 - a torn tail can break the reader or the decompressor anywhere
            self.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__


def recording_files(path: str | Path) -> list[Path]:
    """`path` itself, or the .mcap files of a directory in name (= time) order."""
    path = Path(path)
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path]


def is_mcap(path: Path) -> bool:
    """True when the file starts with the MCAP magic bytes (finished, or a .mcap.part with its header flushed)."""
    with open(path, "rb") as f:
        return f.read(len(MCAP0_MAGIC)) == MCAP0_MAGIC


def iter_file(path: Path, problems: dict[Path, str] | None = None) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """(schema, channel, message) of every message of one file, in the order written. If reading stops at a
    cut-off or corrupt record (a .mcap.part always ends so), `problems[path]` says why."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        records = TolerantRecords(f)
        for record in records:
            if isinstance(record, Message):
                channel = channels[record.channel_id]
                yield schemas.get(channel.schema_id), channel, record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Schema):
                schemas[record.id] = record
    if records.error is not None and problems is not None:
        problems[path] = records.error


class Repeats:
    """Which valid messages have been read already, over the files of one recording (see the module
    docstring); invalid payloads are never repeats (the same bad bytes may well be sent twice)."""

    def __init__(self):
        self._seen: set[bytes] = set()
        self._recent: deque[tuple[int, bytes]] = deque()

    def seen_before(self, channel: Channel, message: Message) -> bool:
        if b'"stamp_ns"' not in message.data:
            return False
        while self._recent and self._recent[0][0] < message.log_time - DUPLICATE_WINDOW_NS:
            self._seen.discard(self._recent.popleft()[1])
        digest = hashlib.blake2b(channel.topic.encode() + b"\0" + message.data, digest_size=16).digest()
        if digest in self._seen:
            return True
        self._seen.add(digest)
        self._recent.append((message.log_time, digest))
        return False


def unique_messages(path: str | Path, problems: dict[Path, str] | None = None,
                    repeats: Repeats | None = None, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
    """(channel, message) of every message of a recording (of `topics` only, if given: the others are not
    even checked for repeats), in the order written, each once; `repeats` carries what was read across calls
    (a recording read file by file)."""
    repeats = repeats or Repeats()
    for file in recording_files(path):
        for _, channel, message in iter_file(file, problems):
            if (topics is None or channel.topic in topics) and not repeats.seen_before(channel, message):
                yield channel, message


def read_messages(path: str | Path, topics: set[str] | None = None, problems: dict[Path, str] | None = None,
                  repeats: Repeats | None = None) -> Iterator[Recorded]:
    """Every message of a recording (file or directory), decoded from JSON, in the order written, each once;
    see iter_file for `problems`, unique_messages for `repeats`."""
    for channel, message in unique_messages(path, problems, repeats, topics):
        yield Recorded(channel.topic, message.log_time, json.loads(message.data))


def message_counts(path: str | Path) -> Counter[str]:
    counts: Counter[str] = Counter()
    for channel, _ in unique_messages(path):
        counts[channel.topic] += 1
    return counts
