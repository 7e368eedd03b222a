"""Session config, liveliness, and a clean exit on SIGTERM (no Zenoh exit hang)."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from conftest import dlo_process, free_port, stop_process, wait_for_port, wait_until
from schemas.keys import alive_key
from services.bus import BusConfig, run_service
from services.bus.lifecycle import Service, stop_on_signals


def test_config_maps_to_zenoh_settings(tmp_path):
    cfg = BusConfig(connect=["tcp/127.0.0.1:9"], lease_ms=500).zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 500
    client = BusConfig(mode="client", connect_timeout_ms=250).zenoh_config()
    assert json.loads(client.get_json("connect/timeout_ms")) == 250
    path = tmp_path / "bus.json"
    path.write_text(json.dumps({"mode": "client", "lease_ms": 2000, "rig": "lab"}))
    loaded = BusConfig.from_file(path, rig="bench", connect=None)
    assert (loaded.mode, loaded.lease_ms, loaded.rig) == ("client", 2000, "bench")
    with pytest.raises(ValueError):
        BusConfig(rig="bad/rig")


def test_a_service_that_announces_late_is_not_alive_before(bus, bus_config):
    stop = threading.Event()
    ready, seen_early = threading.Event(), []

    def service():
        with run_service("late", bus_config, stop, announce=False) as svc:
            seen_early.append(bus.wait_alive("late", 0.5))
            svc.announce()
            ready.set()
            svc.wait()

    t = threading.Thread(target=service)
    t.start()
    try:
        assert ready.wait(10) and seen_early == [False]
        assert bus.wait_alive("late", 5.0)
    finally:
        stop.set()
        t.join(10)
    assert not t.is_alive()


class WatchedEvent(threading.Event):
    """An Event that says when a thread first waits on it."""

    def __init__(self):
        super().__init__()
        self.waited_on = threading.Event()

    def wait(self, timeout=None):
        self.waited_on.set()
        return super().wait(timeout)


def blocked(native_id: int) -> bool:
    """The thread is asleep in the kernel (state S in /proc)."""
    stat = Path(f"/proc/self/task/{native_id}/stat").read_text()
    return stat[stat.rindex(")") + 2] == "S"


def test_a_sigterm_caught_by_another_thread_still_stops_the_waiting_main_thread():
    # The kernel may hand a process's SIGTERM to any of its threads (Zenoh has many); Python then only flags
    # the main thread. Here a helper thread takes the signal itself once the main thread sleeps in its wait;
    # the fallback stop after 10 s keeps a failing run from hanging the suite.
    svc = Service("waiter", bus=None, stop=WatchedEvent())
    main_id, sent_at = threading.main_thread().native_id, []

    def signal_self():
        svc.stop.waited_on.wait(10.0)
        wait_until(lambda: blocked(main_id), 10.0, poll_s=0.001)
        sent_at.append(time.monotonic())
        signal.pthread_kill(threading.get_ident(), signal.SIGTERM)
        if not svc.stop.wait(10.0):
            svc.stop.set()

    with stop_on_signals(svc.stop):
        helper = threading.Thread(target=signal_self)
        helper.start()
        assert svc.wait()
        woke_at = time.monotonic()
    helper.join()
    assert woke_at - sent_at[0] < 2.0


def test_a_bounded_wait_returns_false_at_its_timeout():
    svc = Service("waiter", bus=None)
    t0 = time.monotonic()
    assert svc.wait(0.5) is False
    assert 0.5 <= time.monotonic() - t0 < 1.5


def sigterm_exit_s(proc: subprocess.Popen) -> float:
    """Send SIGTERM; seconds until the process exited (asserting exit status 0)."""
    try:
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    return elapsed


def test_the_router_exits_cleanly_on_sigterm_within_2_s():
    port = free_port()
    proc = dlo_process("router", "--listen", f"tcp/127.0.0.1:{port}", stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT, text=True)
    try:
        wait_for_port(port)
    except TimeoutError:
        stop_process(proc)
        raise
    assert sigterm_exit_s(proc) < 2.0


def test_a_service_with_subscribers_exits_cleanly_on_sigterm_within_2_s(router, bus, tmp_path):
    proc = dlo_process("record", "--out", str(tmp_path), "--connect", router, stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT, text=True)
    # Watch the token from before the stop: a fresh look right after the exit could still be answered from
    # state that has not yet processed the recorder's undeclaration (another process, another thread).
    seen, gone = threading.Event(), threading.Event()
    watch = bus.session.liveliness().declare_subscriber(
        alive_key("recorder", bus.rig), lambda s: (seen if s.kind == zenoh.SampleKind.PUT else gone).set(), history=True)
    try:
        if not seen.wait(15.0):
            stop_process(proc)
            pytest.fail("recorder did not come up")
        assert sigterm_exit_s(proc) < 2.0
        assert gone.wait(5.0), "the liveliness token outlived the process"
    finally:
        watch.undeclare()
