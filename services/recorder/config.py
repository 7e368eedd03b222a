"""Settings of a recording: where, what, how often it is made durable and when a new file starts."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field


class RecorderConfig(BaseModel):
    out_dir: Path = Field(Path("runs/recordings"), description="directory of the .mcap files")
    keys: str = Field("dlo/**", description="key expression recorded (every rig by default)")
    prefix: str = Field("dlo", pattern=r"^[A-Za-z0-9_.\-]+$", description="file names are <prefix>-<start time>-<index>.mcap")
    flush_interval_s: float = Field(1.0, gt=0, le=60, description="close the chunk, flush and fsync this often, s "
                                                                  "(at most this much is lost on a SIGKILL)")
    max_file_mb: float = Field(1024.0, gt=0, description="start a new file after about this many MB (1 MB = 1e6 bytes)")
    max_file_s: float = Field(3600.0, gt=0, description="start a new file after this long, s")
    chunk_bytes: int = Field(1_000_000, ge=1024, description="uncompressed size at which a chunk is closed early, bytes")
    invalid_quota_mb: float = Field(100.0, ge=0, description="invalid payloads are written (base64) up to this many MB "
                                                             "in all; past it they are counted, not written, and "
                                                             "every valid message still is")

    @property
    def invalid_quota_bytes(self) -> int:
        return int(self.invalid_quota_mb * 1e6)

    @property
    def max_file_bytes(self) -> int:
        return int(self.max_file_mb * 1e6)
