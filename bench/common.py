"""What the benchmarks share: a router process on a free loopback port, percentiles, the verdict line."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Iterator, Sequence

from services.processes import DLO_COMMAND, free_port, stop_process, wait_for_port  # noqa: F401 - benches import them from here

ROOT = Path(__file__).resolve().parents[1]




def _start(command: list[str], **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(command, cwd=ROOT, env=env, **kwargs)


def spawn(*args: str, **kwargs) -> subprocess.Popen:
    """Start `python ARGS` as a fresh process (never a fork of a process that has a Zenoh session)."""
    return _start([sys.executable, *args], **kwargs)


def spawn_dlo(*args: str, **kwargs) -> subprocess.Popen:
    """Start `dlo ARGS` the same way as `spawn`."""
    return _start([*DLO_COMMAND, *args], **kwargs)


stop = stop_process


@contextlib.contextmanager
def router() -> Iterator[str]:
    """A `dlo router` process on 127.0.0.1 at a free port; yields its endpoint."""
    port = free_port()
    proc = spawn_dlo("router", "--listen", f"tcp/127.0.0.1:{port}", stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port, timeout_s=15)
        yield f"tcp/127.0.0.1:{port}"
    finally:
        stop(proc)


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100), nearest rank."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * len(ordered)) - 1))]


def verdict(met: bool) -> str:
    return "meets the target" if met else "MISSES the target"
