"""A running service: its session, its liveliness token, its health, and a clean stop on SIGINT/SIGTERM.

    with run_service("estimator", bus_config) as svc:
        svc.bus.queryable(...)
        svc.wait()          # until SIGINT or SIGTERM

A service that must be ready before others see it (the recorder: subscribed before anyone publishes) passes
`announce=False` and calls `svc.announce()` once set up; the liveliness token then means "ready".

Closing the session on the way out matters: an open Zenoh session with callbacks keeps the interpreter
alive forever.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Iterator

import zenoh

from services.bus.config import BusConfig
from services.bus.typed import Bus
from services.realtime import Realtime, enter_realtime, leave_realtime

SIGNAL_CHECK_S = 0.2
"""longest a service's main thread waits before it looks for a signal caught by another thread"""


@dataclass
class Service:
    name: str
    bus: Bus
    stop: threading.Event = field(default_factory=threading.Event)
    announced: bool = False

    @property
    def log(self) -> logging.Logger:
        return logging.getLogger(f"dlo.{self.name}")

    def announce(self, settings: dict | None = None) -> None:
        """Declare the liveliness token dlo/<rig>/alive/<name> and publish health "running" (once), with the
        service's effective `settings` (its config as JSON) for the record."""
        if not self.announced:
            self.bus.liveliness_token(self.name)
            self.bus.health(self.name, "running", settings=settings)
            self.announced = True

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until asked to stop (or `timeout_s`); True when stopping.

        Waits in slices of at most SIGNAL_CHECK_S: a SIGTERM the kernel hands to one of Zenoh's threads only
        flags the main thread, which runs the handler when it next runs Python, and an untimed wait never
        does (seen: a recorder still waiting 10 s after its SIGTERM, on a loaded machine)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left = SIGNAL_CHECK_S if deadline is None else min(SIGNAL_CHECK_S, deadline - time.monotonic())
            if self.stop.wait(max(0.0, left)):
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False


def setup_logging(level: int = logging.INFO) -> None:
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """Turn SIGINT and SIGTERM into `stop.set()` while inside (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, lambda *_: stop.set())
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def run_service(name: str, config: BusConfig, stop: threading.Event | None = None, *,
                announce: bool = True, realtime: Realtime | None = None) -> Iterator[Service]:
    """`realtime`: a loop process asks for real-time scheduling first (services/realtime.py), so that the
    session's threads inherit it."""
    stop = stop or threading.Event()
    said = enter_realtime(name, realtime) if realtime is not None else []
    with stop_on_signals(stop), zenoh.open(config.zenoh_config()) as session:
        bus = Bus(session, config.rig)
        svc = Service(name, bus, stop)
        for line in said:
            svc.log.info("--realtime: %s", line)
        if announce:
            svc.announce()
        where = config.listen if config.mode == "router" else config.connect
        svc.log.info("running on rig %s (%s, %s)", config.rig, config.mode, ",".join(where))
        try:
            yield svc
        except Exception as e:
            bus.health(name, "error", f"{type(e).__name__}: {e}")
            raise
        finally:
            stop.set()
            if realtime is not None:
                leave_realtime()
            try:
                bus.health(name, "stopping")
            finally:
                bus.undeclare_all()
        svc.log.info("stopped")
