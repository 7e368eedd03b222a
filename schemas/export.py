"""JSON Schema files for every message, for clients in other languages and for the MCAP recorder."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

from schemas.messages import ALL_MESSAGES, Message


@cache
def json_schema_bytes(model: type[Message]) -> bytes:
    schema = model.model_json_schema()
    schema["$id"] = model.schema_id()
    return json.dumps(schema, sort_keys=True).encode()


def export_schemas(out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for model in ALL_MESSAGES:
        path = out_dir / f"{model.__name__}.schema.json"
        path.write_bytes(json_schema_bytes(model))
        written.append(path)
    return written
