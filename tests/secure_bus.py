"""What the secure-bus tests share: credentials, a TLS router with access control, raw Zenoh sessions by role."""

from __future__ import annotations

import contextlib
import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import zenoh

from conftest import dlo_process, free_port, stop_process, wait_for_port
from services.bus.config import role_config_file
from services.bus.credentials import make_credentials


@dataclass(frozen=True)
class SecureBus:
    credentials: Path
    endpoint: str
    port: int

    def file(self, role: str) -> Path:
        return role_config_file(self.credentials, role)

    def config(self, role: str) -> dict:
        return json.loads(self.file(role).read_text())


def fresh_credentials(credentials: Path, mtls: bool = False) -> str:
    """A fresh stack's credentials for TLS at a free loopback port (`mtls`: client certificates too); the endpoint."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    make_credentials(credentials, endpoint, ["127.0.0.1", "localhost"], mtls)
    return endpoint


@contextlib.contextmanager
def secure_router(credentials: Path, endpoint: str | None = None):
    """`dlo router` on TLS at a free loopback port, with a fresh stack's credentials (or those made for `endpoint`)."""
    endpoint = endpoint or fresh_credentials(credentials)
    port = int(endpoint.rsplit(":", 1)[1])
    proc = dlo_process("router", "--bus-config", str(role_config_file(credentials, "router")), "--listen", endpoint,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        yield SecureBus(credentials, endpoint, port)
    finally:
        stop_process(proc)


def open_raw(config: dict) -> zenoh.Session:
    """A plain Zenoh session from a configuration dict: no code of this project between it and the router."""
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def flush(session: zenoh.Session) -> None:
    """A round trip through the router: what `session` sent before has been handled by the router."""
    list(session.liveliness().get("dlo/**", timeout=2.0))
