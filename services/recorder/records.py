"""What the recorder writes for one received sample: a valid message as it came, or an InvalidMessage.

Channel layout of a recording (one MCAP channel per topic, JSON message encoding, JSON Schema):
- a valid message on key K goes, byte for byte as received, to topic K (e.g. `dlo/sim/robot/state`), whose
  schema is the key's model; channel metadata {"key": K};
- a payload on K that is not JSON, does not validate against K's model, or arrives on a key with no model
  goes to topic `invalid/K` as a `dlo.InvalidMessage/v1` (the error and the bytes in base64); channel
  metadata {"key": K, "invalid": "true"}.
- samples missed and not recovered from the publisher's history go to topic `gap/K` as a
  `dlo.RecordingGap/v1` (the publisher and its first and last missed sequence numbers).
log_time is the receive time; publish_time is the message's stamp_ns (the receive time for invalid ones and
gaps); `sequence` is the publisher's sample number (source_sn), 0 when the sample had none.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

from schemas.base import MAX_JSON_BYTES, Message
from schemas.keys import message_for_key
from schemas.messages import InvalidMessage, RecordingGap
from services.bus.typed import Invalid, decode
from services.recorder.gaps import Gap

INVALID_PREFIX = "invalid/"
GAP_PREFIX = "gap/"


def _max_length(field: str) -> int:
    return next(c.max_length for c in InvalidMessage.model_fields[field].metadata if hasattr(c, "max_length"))


_MAX_KEY = _max_length("key")
_MAX_ERROR = _max_length("error")


def invalid_topic(key: str) -> str:
    return INVALID_PREFIX + key


def is_invalid_topic(topic: str) -> bool:
    return topic.startswith(INVALID_PREFIX)


@dataclass(frozen=True)
class Entry:
    """One message as it goes into the file."""

    topic: str
    key: str
    model: type[Message]
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int = 0

    @property
    def invalid(self) -> bool:
        return self.model is InvalidMessage


def classify(key: str, payload: bytes, receive_ns: int, sequence: int = 0) -> Entry:
    """The entry for `payload` received on `key` at `receive_ns` (ns since the Unix epoch). Never raises."""
    model, size = message_for_key(key), None
    if model is None:
        error = f"no message is defined for key {key!r}"
    else:
        decoded = decode(model, payload, key)
        if not isinstance(decoded, Invalid):
            return Entry(key, key, model, payload, receive_ns, decoded.stamp_ns, sequence)
        error = decoded.error
        if decoded.too_large:  # its start tells what it was; all of it would cost disk and the writer's time
            size, payload = len(payload), payload[:MAX_JSON_BYTES]
    record = InvalidMessage(stamp_ns=receive_ns, key=key[:_MAX_KEY], error=error[:_MAX_ERROR],
                            payload_b64=base64.b64encode(payload).decode(), size_bytes=size)
    return Entry(invalid_topic(key), key, InvalidMessage, record.to_json_bytes(), receive_ns, receive_ns, sequence)


def gap_entry(gap: Gap, noticed_ns: int) -> Entry:
    """The record of samples missed for good, as noticed at `noticed_ns`."""
    record = RecordingGap(stamp_ns=noticed_ns, key=gap.key[:_MAX_KEY], source=gap.source[:200], first_sn=gap.first_sn,
                          last_sn=gap.last_sn, count=max(1, gap.count))
    return Entry(GAP_PREFIX + gap.key, gap.key, RecordingGap, record.to_json_bytes(), noticed_ns, noticed_ns)
