"""The recorder as a bus service: subscribe, record until SIGINT/SIGTERM, finish the file."""

from __future__ import annotations

import threading

from services.bus import BusConfig, run_service
from services.recorder.recorder import Recorder

NAME = "recorder"


def record_until_stopped(recorder: Recorder, bus_config: BusConfig, stop: threading.Event | None = None) -> Recorder:
    """Record `recorder.config.keys` until `stop` is set (or SIGINT/SIGTERM); returns the finished recorder.

    The liveliness token dlo/<rig>/alive/recorder appears only once the subscription is declared, so a
    publisher that waits for it (and for a matching subscriber) loses nothing; what typed publishers put
    before, or while the bus was down, comes from their history.
    """
    recorder.metadata["rig"] = bus_config.rig
    with run_service(NAME, bus_config, stop, announce=False) as svc:
        recorder.start(on_error=lambda _: svc.stop.set())
        try:
            subscriber = svc.bus.subscribe_history(recorder.config.keys, recorder.on_sample, recorder.on_miss)
            svc.announce()
            svc.log.info("recording %s into %s", recorder.config.keys, recorder.current_path)
            svc.wait()
            subscriber.undeclare()  # nothing new after this; the writer drains what is queued
        finally:
            recorder.stop()  # also on an error: a live writer thread would keep the interpreter from exiting
        if recorder.error is not None:
            svc.bus.health(NAME, "error", f"{type(recorder.error).__name__}: {recorder.error}")
    return recorder
