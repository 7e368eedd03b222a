"""How a process joins the bus: mode, endpoints, scouting and lease, as a pydantic model."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Literal

import zenoh
from pydantic import BaseModel, Field, model_validator

from schemas.keys import DEFAULT_RIG

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
"""What a session accepts in one message, bytes (Zenoh's default is 1 GiB): more than any message may be (a
camera frame: 48 MB), and a larger one is dropped while it is reassembled, before anything reads it."""
MAX_MESSAGE_SETTING = "transport/link/rx/max_message_size"
SECURE_CONFIG_NAME = "zenoh.json5"


def role_config_file(credentials: Path, role: str) -> Path:
    """The complete Zenoh configuration of `role` in a secure stack's credentials folder."""
    return Path(credentials) / role / SECURE_CONFIG_NAME


def ca_dir_of(credentials: Path) -> Path:
    """Where the CA of a credentials folder is kept: DIR-ca, beside DIR (never inside what a service is shown)."""
    credentials = Path(credentials)
    return credentials.with_name(credentials.name + "-ca")


FILE_SETTINGS = ("transport/link/tls/listen_certificate", "transport/link/tls/listen_private_key",
                 "transport/link/tls/root_ca_certificate", "transport/auth/usrpwd/dictionary_file")
"""Settings of a Zenoh file that name files: relative ones are relative to the file's own folder."""


def stack_role_file() -> Path | None:
    """In a secure stack the launcher (or the compose file) sets DLO_CREDENTIALS to this process's own role folder,
    which holds its zenoh.json5: that file then; None outside one."""
    credentials = os.environ.get("DLO_CREDENTIALS")
    return Path(credentials) / SECURE_CONFIG_NAME if credentials else None


def connect_from_env() -> str:
    return os.environ.get("DLO_CONNECT", DEFAULT_CONNECT)


class BusConfig(BaseModel):
    """A Zenoh session. Peers connect to the host's router and then talk directly; `client` routes
    everything through the router (use it when the router enforces access control).

    With `zenoh_file` (a role's zenoh.json5 of a secure stack) the session is that file: its mode, TLS and
    credentials; only the endpoints (`connect`, a router's `listen`) and `rig` are taken from here."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=lambda: [connect_from_env()], description="endpoints to connect to")
    listen: list[str] = Field(default_factory=list, description="endpoints to listen on; peers default to loopback, any port")
    multicast_scouting: bool = Field(False, description="discover peers by UDP multicast (off: only through the router)")
    lease_ms: int = Field(1000, ge=100, le=60_000, description="a frozen process is declared gone after this, ms")
    connect_timeout_ms: int = Field(3000, ge=0, description="how long a client waits for the router at open, ms")
    rig: str = Field(DEFAULT_RIG, pattern=r"^[A-Za-z0-9_\-]+$", description="the dlo/<rig>/… namespace")
    extra_json5: dict = Field(default_factory=dict, description="further Zenoh settings, key path → JSON value")
    zenoh_file: Path | None = Field(None, description="a complete Zenoh configuration file the session is made from")

    @model_validator(mode="after")
    def _secured_nodes_are_clients(self) -> "BusConfig":
        if self.zenoh_file is not None and self.mode == "peer":
            raise ValueError("a secured bus runs every node in client mode (peers would bypass the router's "
                             "access control): drop --mode peer")
        return self

    def zenoh_config(self) -> zenoh.Config:
        if self.zenoh_file is not None:
            cfg = zenoh.Config.from_file(str(self.zenoh_file))
            for setting in FILE_SETTINGS:
                named = json.loads(cfg.get_json(setting))
                if isinstance(named, str) and not Path(named).is_absolute():
                    cfg.insert_json5(setting, json.dumps(str(Path(self.zenoh_file).resolve().parent / named)))
            for path, value in (("connect/endpoints", self.connect if self.mode != "router" else None),
                                ("listen/endpoints", self.listen or None)):
                if value:
                    cfg.insert_json5(path, json.dumps(value))
            return cfg
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        connect = [] if self.mode == "router" else self.connect
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
        listen = self.listen or (["tcp/127.0.0.1:0"] if self.mode == "peer" else [])
        if listen:
            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        cfg.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        cfg.insert_json5(MAX_MESSAGE_SETTING, json.dumps(MAX_MESSAGE_BYTES))
        if self.mode == "client":
            cfg.insert_json5("connect/timeout_ms", json.dumps(self.connect_timeout_ms))
        for path, value in self.extra_json5.items():
            cfg.insert_json5(path, json.dumps(value))
        return cfg

    @classmethod
    def from_file(cls, path: Path, **overrides) -> "BusConfig":
        """A JSON file of these fields, or (named *.json5) a complete Zenoh configuration; `overrides` win."""
        if str(path).endswith(".json5"):
            zcfg = zenoh.Config.from_file(str(path))
            mode = json.loads(zcfg.get_json("mode")) or "peer"
            listen = json.loads(zcfg.get_json("listen/endpoints"))
            if isinstance(listen, dict):  # Zenoh's default: per mode
                listen = listen.get(mode, [])
            data = {"zenoh_file": Path(path), "mode": mode,
                    "connect": json.loads(zcfg.get_json("connect/endpoints")) or [connect_from_env()],
                    "listen": listen if mode == "router" else []}
        else:
            data = json.loads(Path(path).read_text())
        data.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(data)
