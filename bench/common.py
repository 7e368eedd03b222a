"""What the benchmarks share: a router process on a free loopback port, percentiles, the verdict line."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator, Sequence

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(*args: str, **kwargs) -> subprocess.Popen:
    """Start `python ARGS` as a fresh process (never a fork of a process that has a Zenoh session)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env, **kwargs)


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def router() -> Iterator[str]:
    """A `dlo router` process on 127.0.0.1 at a free port; yields its endpoint."""
    port = free_port()
    proc = spawn("-m", "services.cli", "router", "--listen", f"tcp/127.0.0.1:{port}",
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 15
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the router did not start")
            time.sleep(0.02)
        yield f"tcp/127.0.0.1:{port}"
    finally:
        stop(proc)


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100), nearest rank."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * len(ordered)) - 1))]


def verdict(met: bool) -> str:
    return "meets the target" if met else "MISSES the target"
