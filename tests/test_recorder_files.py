"""The recorder's file handling without a bus: classification, rotation, the .part rename, torn files and recovery."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import messages as m
from schemas.examples import concrete_suffix, example
from schemas.keys import ALL_KEYS, ROBOT_STATE
from services.recorder.config import RecorderConfig
from services.recorder.mcap_file import McapFile
from services.recorder.reader import message_counts, read_messages
from services.recorder.records import classify, invalid_topic, is_invalid_topic
from services.recorder.recorder import Recorder
from services.recorder.recover import default_output, recover

STATE_KEY = ROBOT_STATE.on()


def state_bytes(i: int) -> bytes:
    return example(m.EndEffectorState, i).to_json_bytes()


def test_valid_payload_is_kept_byte_for_byte_with_its_stamp_as_publish_time():
    msg = example(m.EndEffectorState, 3)
    entry = classify(STATE_KEY, msg.to_json_bytes(), receive_ns=msg.stamp_ns + 500)
    assert (entry.topic, entry.model, entry.invalid) == (STATE_KEY, m.EndEffectorState, False)
    assert entry.data == msg.to_json_bytes()
    assert (entry.publish_time_ns, entry.log_time_ns) == (msg.stamp_ns, msg.stamp_ns + 500)


@pytest.mark.parametrize("key, payload, why", [
    (STATE_KEY, b"\xff\x00 not json", "Invalid JSON"),
    (STATE_KEY, example(m.VelocityCommand).to_json_bytes(), "EndEffectorState"),
    (STATE_KEY, state_bytes(0).replace(b'"seq":0', b'"seq":-1'), "seq"),
    ("dlo/sim/no/such/key", b"{}", "no message is defined"),
    ("dlo/sim/health/a/b", example(m.ServiceHealth).to_json_bytes(), "no message is defined"),
])
def test_bad_payload_becomes_an_invalid_message_with_the_bytes(key, payload, why):
    entry = classify(key, payload, receive_ns=123)
    assert entry.invalid and entry.topic == invalid_topic(key) and is_invalid_topic(entry.topic)
    record = m.InvalidMessage.model_validate_json(entry.data)
    assert record.key == key and why in record.error
    assert base64.b64decode(record.payload_b64) == payload
    assert entry.publish_time_ns == entry.log_time_ns == 123


def test_oversized_key_and_error_are_truncated_not_fatal():
    key = "dlo/sim/" + "x" * 5000
    entry = classify(key, b"\x00" * 10, receive_ns=1)
    assert m.InvalidMessage.model_validate_json(entry.data).key == key[:1000]


def run_recorder(tmp_path: Path, items: list[tuple[str, bytes]], pause_every: int = 0, pause_s: float = 0.0,
                 **config) -> Recorder:
    rec = Recorder(RecorderConfig(out_dir=tmp_path, **config))
    rec.start()
    for i, (key, payload) in enumerate(items):
        rec.ingest(key, payload)
        if pause_every and (i + 1) % pause_every == 0:
            time.sleep(pause_s)
    rec.stop()
    assert rec.error is None
    return rec


def test_every_key_gets_its_channel_schema_and_exact_count(tmp_path):
    items = [(f"dlo/sim/{concrete_suffix(k)}", example(k.message, i).to_json_bytes()) for i in range(5) for k in ALL_KEYS]
    items.append((STATE_KEY, b"garbage"))
    rec = run_recorder(tmp_path, items)
    assert list(tmp_path.glob("*.part")) == [] and rec.files == sorted(tmp_path.glob("*.mcap"))
    with open(rec.files[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert summary.statistics.message_count == len(items)
        for key, payload in items[:len(ALL_KEYS)]:
            schema = summary.schemas[topics[key].schema_id]
            model = next(k.message for k in ALL_KEYS if f"dlo/sim/{concrete_suffix(k)}" == key)
            assert (schema.name, schema.encoding) == (model.schema_id(), "jsonschema")
            assert json.loads(schema.data)["type"] == "object"
            assert summary.statistics.channel_message_counts[topics[key].id] == 5
        assert topics[invalid_topic(STATE_KEY)].metadata == {"key": STATE_KEY, "invalid": "true"}
    assert rec.counts == message_counts(rec.files[0])
    assert "final file: " + str(rec.files[-1]) in rec.summary()


def test_rotates_by_size_and_loses_nothing(tmp_path):
    items = [(STATE_KEY, state_bytes(i)) for i in range(600)]
    rec = run_recorder(tmp_path, items, max_file_mb=0.05)
    assert len(rec.files) >= 3
    assert [r.message["seq"] for r in read_messages(tmp_path)] == list(range(600))
    for f in rec.files:
        with open(f, "rb") as fh:
            make_reader(fh).get_summary()  # every rotated file is finished


def test_past_the_quota_junk_is_counted_not_written_and_every_valid_message_is(tmp_path):
    junk = b"x" * 200_000
    items = [item for i in range(20) for item in ((STATE_KEY, junk), (STATE_KEY, state_bytes(i)))]
    rec = run_recorder(tmp_path, items, invalid_quota_mb=1.0)
    written = list(read_messages(tmp_path))
    assert [r.message["seq"] for r in written if not is_invalid_topic(r.topic)] == list(range(20))
    kept = [r for r in written if is_invalid_topic(r.topic)]
    assert 0 < len(kept) < 20 and rec.invalid_dropped == 20 - len(kept)  # 1 MB in all ...
    assert sum(len(r.message["payload_b64"]) for r in kept) <= 1_000_000
    assert {(r.message["size_bytes"], len(r.message["payload_b64"])) for r in kept} == {(200_000, 87384)}  # ... each
    # longer than a message may be, so only its first 64 KiB, base64
    assert f"quota of 1 MB reached): {rec.invalid_dropped}" in rec.summary()


def test_rotates_by_time(tmp_path):
    items = [(STATE_KEY, state_bytes(i)) for i in range(8)]
    rec = run_recorder(tmp_path, items, pause_every=2, pause_s=0.3, max_file_s=0.25, flush_interval_s=0.05)
    assert len(rec.files) >= 3
    assert [r.message["seq"] for r in read_messages(tmp_path)] == list(range(8))


def write_part(tmp_path: Path, synced: int, unsynced: int) -> Path:
    """A .mcap.part as a killed recorder leaves it: `synced` messages fsynced, then more never flushed."""
    f = McapFile(tmp_path / "rec.mcap", chunk_bytes=10_000_000, metadata={"test": "1"})
    for i in range(synced + unsynced):
        f.write(classify(STATE_KEY, state_bytes(i), receive_ns=i + 1))
        if i + 1 == synced:
            f.sync()
    f._stream.flush()  # some unsynced bytes may reach the disk too: they must not confuse recovery
    return f.part_path


def test_a_part_file_cannot_be_opened_normally_but_recovers_what_was_synced(tmp_path):
    part = write_part(tmp_path, synced=40, unsynced=7)
    with open(part, "rb") as fh, pytest.raises(Exception):
        make_reader(fh).get_summary()
    assert default_output(part) == tmp_path / "rec.mcap"
    result = recover(part)
    assert result.output == tmp_path / "rec.mcap" and result.stopped_at is not None
    with open(result.output, "rb") as fh:
        reader = make_reader(fh)
        seqs = [json.loads(msg.data)["seq"] for _, _, msg in reader.iter_messages()]
        assert [md.metadata["test"] for md in reader.iter_metadata()] == ["1"]
    assert seqs == list(range(40))
    assert [r.message["seq"] for r in read_messages(part)] == list(range(40))
    with pytest.raises(FileExistsError):
        recover(part)


@pytest.mark.parametrize("cut", [0.3, 0.6, 0.95])
def test_recovery_of_a_torn_file_keeps_every_complete_chunk(tmp_path, cut):
    f = McapFile(tmp_path / "torn.mcap", chunk_bytes=10_000_000, metadata={})
    for i in range(100):
        f.write(classify(STATE_KEY, state_bytes(i), receive_ns=i + 1))
        if (i + 1) % 10 == 0:
            f.sync()
    data = f.part_path.read_bytes()
    f.part_path.write_bytes(data[: int(len(data) * cut)])
    result = recover(f.part_path, tmp_path / "out.mcap")
    seqs = [r.message["seq"] for r in read_messages(result.output)]
    assert seqs == list(range(len(seqs))) and len(seqs) % 10 == 0
    assert len(seqs) >= 10 * int(cut * 10) - 10  # chunks are about the same size: all but the torn one


def test_recovering_a_finished_file_copies_it_once(tmp_path):
    rec = run_recorder(tmp_path, [(STATE_KEY, state_bytes(i)) for i in range(30)])
    result = recover(rec.files[0], tmp_path / "copy.mcap")
    assert result.stopped_at is None
    assert message_counts(result.output) == message_counts(rec.files[0]) == {STATE_KEY: 30}


def test_a_message_recorded_twice_is_read_once_and_invalid_payloads_as_they_came(tmp_path):
    # live, then again from the publisher's history: the same bytes, stamp_ns included
    first = state_bytes(0)
    items = [(STATE_KEY, first), (STATE_KEY, state_bytes(1)), (STATE_KEY, first),
             (STATE_KEY, b"garbage"), (STATE_KEY, b"garbage")]
    rec = run_recorder(tmp_path, items)
    assert rec.counts[STATE_KEY] == 3  # everything that arrived is written
    assert [r.message["seq"] for r in read_messages(tmp_path, topics={STATE_KEY})] == [0, 1]
    assert message_counts(tmp_path) == {STATE_KEY: 2, invalid_topic(STATE_KEY): 2}


def test_a_repeat_in_a_later_file_is_read_once_file_by_file_too(tmp_path):
    from services.recorder.reader import Repeats

    items = [(STATE_KEY, state_bytes(i)) for i in range(300)]
    items.append(items[5])
    rec = run_recorder(tmp_path, items, max_file_mb=0.05)
    assert len(rec.files) >= 2
    assert [r.message["seq"] for r in read_messages(tmp_path)] == list(range(300))
    repeats = Repeats()  # as `dlo record plot` reads a recording, file by file
    assert [r.message["seq"] for f in rec.files for r in read_messages(f, repeats=repeats)] == list(range(300))
