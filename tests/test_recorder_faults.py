"""Nothing recorded is lost: a recorder killed and restarted gets what it missed from the publishers' history,
and what a bus outage lost for good is written as a gap record (key, first and last missed sequence number)."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from conftest import dlo_process, free_port, stop_process, wait_for_port, wait_until
from secure_bus import secure_router
from schemas.examples import example
from schemas.keys import ROBOT_STATE
from schemas.messages import EndEffectorState
from services.bus import Bus, BusConfig
from services.recorder.reader import read_messages
from services.recorder.records import GAP_PREFIX


def start_recorder(endpoint: str, out: Path, *extra: str) -> subprocess.Popen:
    return dlo_process("record", "--out", str(out), "--connect", endpoint, *extra,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@pytest.fixture(params=["plain", "secure"])
def recorded_bus(request, tmp_path):
    """(endpoint, the recorder's extra arguments, a bus as robot_io): a plain router, or a secure one where the
    recorder and the publisher have their own roles (so the advanced pub/sub keys must be granted)."""
    with contextlib.ExitStack() as stack:
        if request.param == "plain":
            endpoint = request.getfixturevalue("router")
            extra, cfg = (), BusConfig(connect=[endpoint])
        else:
            sec = stack.enter_context(secure_router(tmp_path / "credentials"))
            endpoint = sec.endpoint
            extra, cfg = ("--bus-config", str(sec.file("recorder"))), BusConfig.from_file(sec.file("robot_io"))
        session = stack.enter_context(zenoh.open(cfg.zenoh_config()))
        bus = Bus(session, cfg.rig)
        stack.callback(bus.undeclare_all)
        yield endpoint, extra, bus


def recorded(out: Path, topic: str) -> list[dict]:
    return [r.message for part in sorted(out.glob("*.mcap*")) for r in read_messages(part) if r.topic == topic]


def publish(pub, seqs, period_s: float = 0.02) -> None:
    for i in seqs:
        pub.put(example(EndEffectorState, i))
        time.sleep(period_s)  # pacing: a robot_io-like rate, not a wait for anything


@pytest.mark.slow
def test_a_recorder_killed_and_restarted_records_every_message(recorded_bus, tmp_path):
    """Every message published once the new recorder is up, and the publisher's whole history before it (the
    killed recorder's unflushed second among it), on a plain and on a secure bus: seq 0 to 49, no gap record."""
    router, extra, bus = recorded_bus
    out = tmp_path / "rec"
    first = start_recorder(router, out, *extra)
    try:
        assert bus.wait_alive("recorder", 15.0)
        pub = bus.publisher(ROBOT_STATE)
        publish(pub, range(0, 20))
        first.send_signal(signal.SIGKILL)  # its last second of messages was never flushed
        first.wait(10)
        publish(pub, range(20, 40))  # nobody records these now
        second = start_recorder(router, out, *extra)
        try:
            assert bus.wait_alive("recorder", 15.0)
            publish(pub, range(40, 50))
            # the history comes once the new recorder has discovered this publisher: wait for it to be written
            # (flushed every second) before stopping, rather than stop at once and hope it was in time
            wait_until(lambda: {m["seq"] for m in recorded(out, ROBOT_STATE.on())} >= set(range(50)), 15.0)
        finally:
            assert stop_process(second) == 0
    finally:
        stop_process(first)
    seqs = {m["seq"] for m in recorded(out, ROBOT_STATE.on())}
    assert seqs == set(range(50)), f"missing {sorted(set(range(50)) - seqs)}"
    assert recorded(out, GAP_PREFIX + ROBOT_STATE.on()) == []


@pytest.mark.slow
def test_what_a_bus_outage_lost_for_good_is_a_gap_record(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"

    def start_router() -> subprocess.Popen:
        proc = dlo_process("router", "--listen", endpoint, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_port(port)
        return proc

    out = tmp_path / "rec"
    router = start_router()
    recorder = start_recorder(endpoint, out, "--mode", "client")  # through the router: the outage cuts it off
    try:
        with zenoh.open(BusConfig(mode="client", connect=[endpoint]).zenoh_config()) as session:
            bus = Bus(session, "sim", history_samples=5)
            assert bus.wait_alive("recorder", 15.0)
            pub = bus.publisher(ROBOT_STATE)
            assert pub.wait_matched(5.0)
            publish(pub, range(0, 10))
            stop_process(router)
            publish(pub, range(10, 30))  # sample numbers 10..29: only the last 5 stay in the history
            router = start_router()
            assert bus.wait_alive("recorder", 15.0) and pub.wait_matched(15.0)
            publish(pub, range(30, 40))
            gap_topic = GAP_PREFIX + ROBOT_STATE.on()
            assert wait_until(lambda: recorded(out, gap_topic) and 39 in {m["seq"] for m in recorded(out, ROBOT_STATE.on())},
                              timeout_s=10)
            bus.undeclare_all()
        assert stop_process(recorder) == 0
    finally:
        stop_process(recorder)
        stop_process(router)
    seqs = {m["seq"] for m in recorded(out, ROBOT_STATE.on())}
    gaps = recorded(out, GAP_PREFIX + ROBOT_STATE.on())
    assert len(gaps) == 1
    gap = gaps[0]
    assert gap["key"] == ROBOT_STATE.on() and gap["count"] == gap["last_sn"] - gap["first_sn"] + 1
    missed = set(range(gap["first_sn"], gap["last_sn"] + 1))  # example i is the publisher's sample i
    assert seqs | missed == set(range(40)) and not seqs & missed
    assert gap["first_sn"] == 10 and gap["last_sn"] < 29  # some of the outage's samples came from the history
