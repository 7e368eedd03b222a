"""`dlo record` as a process on a real router: every message recorded, SIGTERM finishes, SIGKILL recovers,
bad payloads recorded as invalid."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from schemas.examples import concrete_suffix, example
from schemas.keys import ALL_KEYS, ROBOT_STATE
from schemas.messages import ALL_MESSAGES, EndEffectorState, InvalidMessage, JacobianRequest, RecordingGap, Transition
from services.recorder.reader import message_counts, read_messages
from services.recorder.records import invalid_topic
from conftest import dlo_process, stop_process, wait_until

N = 15


@pytest.fixture
def recorder(router, bus, tmp_path):
    """A `dlo record` process, subscribed (its liveliness token is up); yields (process, out_dir)."""
    out = tmp_path / "rec"
    proc = dlo_process("record", "--out", str(out), "--connect", router,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert bus.wait_alive("recorder", 15.0), "recorder did not come up"
        yield proc, out
    finally:
        stop_process(proc)
        proc.stdout.close()


def terminate(proc: subprocess.Popen) -> tuple[float, str]:
    """SIGTERM; returns (seconds until exit, output). Fails if the process did not exit cleanly."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=10)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, out
    return elapsed, out


def wait_recorded(out: Path, done, timeout_s: float = 10.0) -> None:
    """Poll the growing .mcap.part (flushed every second) until `done(counts per topic)`."""
    def counts() -> dict:
        parts = list(out.glob("*.mcap.part"))
        return message_counts(parts[0]) if parts else {}

    assert wait_until(lambda: done(counts()), timeout_s, poll_s=0.05), f"not recorded in {timeout_s} s: {counts()}"


def finished_file(out: Path) -> Path:
    assert list(out.glob("*.part")) == []
    files = list(out.glob("*.mcap"))
    assert len(files) == 1, files
    return files[0]


def test_every_message_kind_from_another_process_is_recorded_exactly(router, recorder):
    proc, out = recorder
    pub = dlo_process("record", "examples", "--count", str(N), "--wait-for", "recorder", "--connect", router,
                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub_out, _ = pub.communicate(timeout=30)
    assert pub.returncode == 0, pub_out
    expected = {f"dlo/sim/{concrete_suffix(k)}": k.message for k in ALL_KEYS}
    wait_recorded(out, lambda counts: all(counts.get(t, 0) >= N for t in expected))
    elapsed, summary = terminate(proc)
    assert elapsed < 2.0, f"recorder took {elapsed:.2f} s to stop"
    path = finished_file(out)
    assert f"final file: {path}" in summary
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if channel.topic in ("dlo/sim/health/recorder", "dlo/sim/health/router"):
                continue  # the services' own health is on the bus too
            model = expected[channel.topic]
            assert (schema.name, schema.encoding, channel.message_encoding) == (model.schema_id(), "jsonschema", "json")
            assert json.loads(schema.data)["$id"] == model.schema_id()
            decoded = model.model_validate_json(message.data)
            assert message.publish_time == decoded.stamp_ns <= message.log_time
            if model is JacobianRequest:
                assert isinstance(decoded.transition, Transition)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {topic: N for topic in expected}
    # every model crosses the bus: on a key, or nested (Transition), or as the record of a bad payload or a gap
    assert {k.message for k in ALL_KEYS} | {Transition, InvalidMessage, RecordingGap} == set(ALL_MESSAGES)


def test_kill9_then_recover_loses_at_most_the_last_second(router, bus, recorder, tmp_path):
    proc, out = recorder
    pub = bus.publisher(ROBOT_STATE)
    assert pub.wait_matched(10.0)
    sent: list[int] = []  # stamp_ns of each seq
    rate_hz, duration_s = 200.0, 2.6
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < duration_s:
        msg = example(EndEffectorState, i)
        pub.put(msg)
        sent.append(msg.stamp_ns)
        i += 1
        time.sleep(max(0.0, t0 + i / rate_hz - time.monotonic()))
    proc.send_signal(signal.SIGKILL)
    killed_ns = time.time_ns()
    proc.wait(10)
    part = next(out.glob("*.mcap.part"))

    rec = dlo_process("record", "recover", str(part), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rec_out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, rec_out
    recovered = [r.message["seq"] for r in read_messages(part.with_name(part.name[: -len(".part")]))
                 if r.topic == ROBOT_STATE.on()]
    assert recovered == list(range(len(recovered))), "recovered messages must be a gap-free prefix"
    # everything published more than a second (+0.3 s of scheduling slack on a loaded machine) before the kill
    must_have = sum(1 for stamp in sent if stamp < killed_ns - 1.3e9)
    assert must_have > 100
    assert len(recovered) >= must_have, f"lost {len(sent) - len(recovered)} of {len(sent)}"


def test_garbage_and_wrong_schema_on_every_key_are_recorded_as_invalid(router, bus, recorder):
    proc, out = recorder
    keys = [f"dlo/sim/{concrete_suffix(k)}" for k in ALL_KEYS] + ["dlo/sim/not/a/key"]
    models = [k.message for k in ALL_KEYS] + [None]
    wrong = {k: example(next(o for o in ALL_MESSAGES if o is not model)).to_json_bytes() for k, model in zip(keys, models)}
    garbage = [b"\x00\xff garbage", b"{not json", b"[]", b'{"stamp_ns": "soon"}']
    session = bus.session
    publishers = {k: session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k in keys}
    try:
        assert wait_until(lambda: all(p.matching_status.matching for p in publishers.values()), 10), \
            "recorder subscription not seen"
        for k, p in publishers.items():
            for g in garbage:
                p.put(g)
            p.put(wrong[k])
        bus.put(ROBOT_STATE, example(EndEffectorState, 7))  # still recording valid ones afterwards
    finally:
        for p in publishers.values():
            p.undeclare()
    wait_recorded(out, lambda counts: counts.get(ROBOT_STATE.on(), 0) == 1)
    assert proc.poll() is None, "the recorder crashed"
    terminate(proc)
    records = list(read_messages(finished_file(out)))
    for k in keys:
        invalid = [InvalidMessage.model_validate(r.message) for r in records if r.topic == invalid_topic(k)]
        assert len(invalid) == len(garbage) + 1, k
        assert all(rec.key == k and rec.error for rec in invalid)
    assert [r.message["seq"] for r in records if r.topic == ROBOT_STATE.on()] == [7]
