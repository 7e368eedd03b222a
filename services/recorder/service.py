"""The recorder as a bus service: subscribe, record until SIGINT/SIGTERM, finish the file."""

from __future__ import annotations

import threading

from services.bus import BusConfig, run_service
from services.recorder.recorder import Recorder

NAME = "recorder"
UNDECLARE_WAIT_S = 3.0
"""How long the stop waits for the subscription to go before it finishes the file anyway, s: the stack's stop
gives the recorder 10 s before SIGKILL, which would leave a .mcap.part (whole, but for `dlo record recover`)."""


def undeclare_within(subscriber, timeout_s: float, log) -> None:
    """Undeclare `subscriber`, waiting at most `timeout_s` (on a loaded machine the history subscriber's
    undeclare has taken longer than the stop allows); what arrives meanwhile is still written."""
    done = threading.Thread(target=subscriber.undeclare, name="recorder-undeclare", daemon=True)
    done.start()
    done.join(timeout_s)
    if done.is_alive():
        log.warning("the subscription was not undeclared within %.1f s: finishing the file now", timeout_s)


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
            undeclare_within(subscriber, UNDECLARE_WAIT_S, svc.log)  # nothing new after this
        finally:
            recorder.stop()  # also on an error: a live writer thread would keep the interpreter from exiting
        if recorder.error is not None:
            svc.bus.health(NAME, "error", f"{type(recorder.error).__name__}: {recorder.error}")
    return recorder
