"""Session config, liveliness, and a clean exit on SIGTERM (no Zenoh exit hang)."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import pytest
import zenoh

from conftest import dlo_process, free_port, stop_process, wait_for_port
from schemas.keys import alive_key
from services.bus import BusConfig, run_service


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
