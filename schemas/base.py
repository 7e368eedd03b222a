"""The envelope every bus message shares, and the validated array types the messages are built of."""

from __future__ import annotations

import math
import time
from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

ClockName = Literal["wall", "sim"]
"""wall: real time, robot_io steps on its own 10 Hz schedule; sim: lockstep, one step per command (`--clock`)."""
FeatureSource = Literal["twin", "vision"]
"""Where the controller's features come from: the twin's ground truth or the camera (`--features`)."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
"""A float that is neither NaN nor infinite."""

MAX_FEATURES = 64
MAX_DOF = 24
MAX_INT64 = 2**63 - 1
"""The largest sequence number or time in ns a message may carry (what any client's int64 holds)."""
MAX_JSON_BYTES = 64 * 1024
"""A message's JSON is at most this long, bytes, unless its class says otherwise (checked before parsing: a
payload of 10^6 points costs a length comparison, not seconds of the receiving thread)."""
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Quat = Annotated[list[Finite], Field(min_length=4, max_length=4, description="unit quaternion, x y z w")]
Point = Annotated[list[Finite], Field(min_length=2, max_length=3, description="position in the world frame, m")]


def now_ns() -> int:
    return time.time_ns()


class Message(BaseModel):
    """Base of every bus message.

    Each subclass declares `kind: Literal["dlo.<Name>/v<version>"]` with that default, so the name and the
    version travel in the JSON and any client, in any language, can tell messages apart.
    """

    model_config = ConfigDict(extra="forbid")
    max_json_bytes: ClassVar[int] = MAX_JSON_BYTES

    stamp_ns: int = Field(default_factory=now_ns, ge=0, le=MAX_INT64, description="publish time, ns since the Unix epoch")

    @classmethod
    def schema_id(cls) -> str:
        return cls.model_fields["kind"].default

    def to_json_bytes(self) -> bytes:
        return self.model_dump_json().encode()

    @classmethod
    def from_json_bytes(cls, data: bytes):
        return cls.model_validate_json(data)


def same_shape(rows: list[list[float]], width: int | None = None) -> int:
    """Width shared by every row; raises ValueError when rows differ or differ from `width`."""
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise ValueError(f"rows have different lengths {sorted(widths)}")
    w = widths.pop() if widths else (width or 0)
    if width is not None and rows and w != width:
        raise ValueError(f"rows have length {w}, expected {width}")
    return w


def settings_record(config: BaseModel) -> dict:
    """A pydantic configuration as JSON-ready data for the record (ServiceHealth.settings): non-finite floats
    become the strings "inf", "-inf", "nan", which the same model reads back (JSON has no such numbers)."""

    def fix(value):
        if isinstance(value, float) and not math.isfinite(value):
            return str(value)
        if isinstance(value, dict):
            return {k: fix(v) for k, v in value.items()}
        if isinstance(value, list):
            return [fix(v) for v in value]
        return value

    return fix(config.model_dump(mode="json"))
