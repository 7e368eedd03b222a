"""Shared fixtures: a real Zenoh router on loopback at a free port, and sessions that are always closed."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from services.bus import Bus, BusConfig
from services.processes import DLO_COMMAND, free_port, stop_process, wait_for_port  # noqa: F401 - tests import them from here

ROOT = Path(__file__).resolve().parents[1]


def wait_until(predicate, timeout_s: float = 5.0, poll_s: float = 0.005) -> bool:
    """True as soon as `predicate()` holds, False once `timeout_s` has passed without it."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll_s)
    return True


def wait_for(get, timeout_s: float = 5.0, poll_s: float = 0.005):
    """The first value of `get()` that is not None, or None once `timeout_s` has passed without one."""
    got: list = [None]

    def ready() -> bool:
        got[0] = get()
        return got[0] is not None

    return got[0] if wait_until(ready, timeout_s, poll_s) else None


def dlo_process(*args: str, env: dict | None = None, **kwargs) -> subprocess.Popen:
    """Start `dlo ARGS` as a separate process (spawned, never forked from a process with a session)."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    return subprocess.Popen([*DLO_COMMAND, *args], cwd=ROOT, env=full_env, **kwargs)


def dlo(*args: str, env: dict | None = None, timeout: float = 120, cwd=ROOT, endpoint: str | None = None,
        inherit_env: bool = True, **kwargs) -> subprocess.CompletedProcess:
    """Run `dlo ARGS` to its end in a process of its own, its output captured as text. Its environment: this one's
    (none of it with `inherit_env=False`), then `env`, then DLO_CONNECT=`endpoint` if one is given, and
    PYTHONUNBUFFERED=1; `kwargs` go to `subprocess.run` (input=, ...)."""
    full_env = {**(os.environ if inherit_env else {}), **(env or {}), **({"DLO_CONNECT": endpoint} if endpoint else {}),
                "PYTHONUNBUFFERED": "1"}
    return subprocess.run([*DLO_COMMAND, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=full_env,
                          **kwargs)


@pytest.fixture
def router():
    """Endpoint of a `dlo router` process on 127.0.0.1 at a free port."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = dlo_process("router", "--listen", endpoint, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        yield endpoint
    finally:
        stop_process(proc)


@pytest.fixture
def bus_config(router) -> BusConfig:
    return BusConfig(connect=[router])


@pytest.fixture
def bus(bus_config):
    """A typed bus on a peer session connected to the router; closed after the test."""
    with zenoh.open(bus_config.zenoh_config()) as session:
        b = Bus(session, bus_config.rig)
        yield b
        b.undeclare_all()


@pytest.fixture(scope="session")
def goal_2d_file(tmp_path_factory) -> Path:
    """`dlo goals make --task 2d --dlo test --count 1 --seed 2`: the one 2D goal the stack tests send, made once
    per session (each of them made it again before)."""
    return make_goal_file(tmp_path_factory.mktemp("goal-2d") / "goals.json", "2d")


def make_goal_file(path: Path, task: str) -> Path:
    """`dlo goals make --task TASK --dlo test --count 1 --seed 2 --out PATH`, in a process of its own."""
    made = dlo("goals", "make", "--task", task, "--dlo", "test", "--count", "1", "--seed", "2", "--out", str(path),
               timeout=300)
    assert made.returncode == 0, made.stdout + made.stderr
    return path
