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


@contextlib.contextmanager
def secure_router(credentials: Path):
    """`dlo router` with a fresh stack's credentials on TLS at a free loopback port."""
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    make_credentials(credentials, endpoint, ["127.0.0.1", "localhost"])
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
