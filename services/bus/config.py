"""How a process joins the bus: mode, endpoints, scouting and lease, as a pydantic model."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Literal

import zenoh
from pydantic import BaseModel, Field

from schemas.keys import DEFAULT_RIG

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def connect_from_env() -> str:
    return os.environ.get("DLO_CONNECT", DEFAULT_CONNECT)


class BusConfig(BaseModel):
    """A Zenoh session. Peers connect to the host's router and then talk directly; `client` routes
    everything through the router (use it when the router enforces access control)."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=lambda: [connect_from_env()], description="endpoints to connect to")
    listen: list[str] = Field(default_factory=list, description="endpoints to listen on; peers default to loopback, any port")
    multicast_scouting: bool = Field(False, description="discover peers by UDP multicast (off: only through the router)")
    lease_ms: int = Field(1000, ge=100, le=60_000, description="a frozen process is declared gone after this, ms")
    connect_timeout_ms: int = Field(3000, ge=0, description="how long a client waits for the router at open, ms")
    rig: str = Field(DEFAULT_RIG, pattern=r"^[A-Za-z0-9_\-]+$", description="the dlo/<rig>/… namespace")
    extra_json5: dict = Field(default_factory=dict, description="further Zenoh settings, key path → JSON value")

    def zenoh_config(self) -> zenoh.Config:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        connect = [] if self.mode == "router" else self.connect
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
        listen = self.listen or (["tcp/127.0.0.1:0"] if self.mode == "peer" else [])
        if listen:
            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        cfg.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.mode == "client":
            cfg.insert_json5("connect/timeout_ms", json.dumps(self.connect_timeout_ms))
        for path, value in self.extra_json5.items():
            cfg.insert_json5(path, json.dumps(value))
        return cfg

    @classmethod
    def from_file(cls, path: Path, **overrides) -> "BusConfig":
        data = json.loads(Path(path).read_text())
        data.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(data)
