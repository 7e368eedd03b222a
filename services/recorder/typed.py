"""A recording as typed messages: each record of the chosen keys decoded into its schema, in the order written.

    for rec in typed_records(paths, rig="sim", keys=(ROBOT_STATE, CONTROLLER_STATUS)):
        rec.key, rec.log_time_ns, rec.message          # rec.message: an EndEffectorState, ...

Records that are InvalidMessage or no longer validate are counted in `skipped` (per topic), never raised.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from pydantic import ValidationError

from schemas.base import Message
from schemas.keys import Key
from services.recorder.reader import Repeats, unique_messages


@dataclass(frozen=True)
class Typed:
    key: Key
    log_time_ns: int
    message: Message


def typed_records(paths: Iterable[str | Path], rig: str, keys: Iterable[Key],
                  skipped: Counter[str] | None = None) -> Iterator[Typed]:
    """Every record of `keys` on `rig` in `paths` (files or directories, in the order given, one recording),
    decoded, each once."""
    by_topic = {k.on(rig): k for k in keys}
    repeats = Repeats()  # the paths are one recording: a message written twice is read once
    for path in paths:
        for channel, record in unique_messages(path, repeats=repeats, topics=set(by_topic)):
            key = by_topic[channel.topic]
            try:
                message = key.message.model_validate_json(record.data)
            except ValidationError:
                if skipped is not None:
                    skipped[channel.topic] += 1
                continue
            yield Typed(key, record.log_time, message)
