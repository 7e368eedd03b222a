"""Local processes and ports: what the launcher, the bus-driven eval, the tests and the benchmarks share."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

DLO_COMMAND: list[str] = [sys.executable, "-m", "services.cli"]
"""The `dlo` command as a child process of this interpreter (the same Python, whatever venv): [*DLO_COMMAND, *args]."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout_s: float = 10.0, host: str = "127.0.0.1") -> None:
    """Return once something accepts TCP connections on `host`:`port`; TimeoutError after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.02)
    raise TimeoutError(f"nothing listens on {host}:{port} after {timeout_s:g} s")


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> int | None:
    """SIGTERM, then SIGKILL after `timeout_s`; returns the exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode
