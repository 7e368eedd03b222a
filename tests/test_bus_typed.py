"""Typed publish / subscribe / query on a real router: messages arrive decoded, bad payloads never crash."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

from schemas.examples import concrete_suffix, example
from schemas.keys import ALL_KEYS, JACOBIAN, ROBOT_COMMAND
from schemas.messages import ALL_MESSAGES, JacobianReply, JacobianRequest, VelocityCommand
from services.bus import Bus, Invalid, decode
from tests.conftest import wait_for, wait_until

CONCRETE = [(f"dlo/sim/{concrete_suffix(k)}", k.message) for k in ALL_KEYS]


@pytest.fixture
def other(bus_config):
    """A second peer session (another participant on the bus), closed after."""
    with zenoh.open(bus_config.zenoh_config()) as session:
        b = Bus(session, bus_config.rig)
        yield b
        b.undeclare_all()


def test_decode_turns_any_bad_payload_into_invalid():
    good = example(VelocityCommand, 2)
    assert decode(VelocityCommand, good.to_json_bytes()) == good
    for payload in (b"", b"\xff\xfe", b"null", b"{}", b'{"kind": "dlo.VelocityCommand/v1"}', b"[1, 2]"):
        bad = decode(VelocityCommand, payload, "k")
        assert isinstance(bad, Invalid) and bad.key == "k" and bad.payload == payload
        assert bad.error.startswith("VelocityCommand")


def test_publisher_refuses_the_wrong_message_type(bus):
    pub = bus.publisher(ROBOT_COMMAND)
    with pytest.raises(TypeError):
        pub.put(example(JacobianRequest))


def test_typed_messages_arrive_decoded(bus, other):
    box = other.latest(ROBOT_COMMAND)
    pub = bus.publisher(ROBOT_COMMAND)
    assert pub.wait_matched(10.0)
    sent = [example(VelocityCommand, i) for i in range(5)]
    for msg in sent:
        pub.put(msg)
    assert box.wait_for(lambda m: m.seq == 4, 5.0) == sent[-1]
    assert box.count == 5


def test_garbage_and_wrong_schema_on_every_key_reach_on_invalid_and_the_subscriber_survives(bus, other):
    got: dict[str, list] = {k: [] for k, _ in CONCRETE}
    bad: dict[str, list[Invalid]] = {k: [] for k, _ in CONCRETE}
    lock = threading.Lock()

    def make_handlers(key):
        def on_message(msg):
            with lock:
                got[key].append(msg)
            if len(got[key]) == 1:
                raise RuntimeError("a handler that fails must not take the subscriber down")

        def on_invalid(inv):
            with lock:
                bad[key].append(inv)
        return on_message, on_invalid

    for key, model in CONCRETE:
        on_message, on_invalid = make_handlers(key)
        other.subscribe(key, on_message, model=model, on_invalid=on_invalid)
    pubs = {key: bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) for key, _ in CONCRETE}
    assert wait_until(lambda: all(p.matching_status.matching for p in pubs.values()), 10.0)
    sent = {key: [example(model, i) for i in (0, 1)] for key, model in CONCRETE}
    for key, model in CONCRETE:
        wrong = next(m for m in ALL_MESSAGES if m is not model)
        for payload in (b"\x00garbage", b'{"truncated": ', json.dumps({"kind": model.schema_id(), "stamp_ns": -1}).encode(),
                        example(wrong).to_json_bytes()):
            pubs[key].put(payload)
        for msg in sent[key]:
            pubs[key].put(msg.to_json_bytes())
    assert wait_until(lambda: all(len(got[k]) == 2 and len(bad[k]) == 4 for k, _ in CONCRETE)), (got, bad)
    for key, model in CONCRETE:
        assert got[key] == sent[key]
        assert all(inv.key == key and inv.error.startswith(model.__name__) for inv in bad[key])
    for p in pubs.values():
        p.undeclare()


def reply_for(request: JacobianRequest | Invalid) -> JacobianReply:
    if isinstance(request, Invalid):
        return JacobianReply(ok=False, error=request.error)
    if request.goal_id == "explode":
        raise ValueError("handler bug")
    return JacobianReply(targets=request.targets, model_version="echo")


def test_query_round_trip_and_bad_requests(bus, other):
    other.queryable(JACOBIAN, reply_for)
    request = example(JacobianRequest)
    reply = wait_for(lambda: bus.query(JACOBIAN, request), 10)  # until the queryable is known
    assert isinstance(reply, JacobianReply) and reply.ok and reply.targets == request.targets
    # a garbage request gets an answer saying why
    replies = list(bus.session.get(bus.key(JACOBIAN), payload=b"\x00\x01", timeout=2.0))
    refused = decode(JacobianReply, replies[0].ok.payload.to_bytes())
    assert not refused.ok and "JacobianRequest" in refused.error
    # a failing handler becomes an error reply, not a dead queryable
    broken = bus.query(JACOBIAN, request.model_copy(update={"goal_id": "explode"}))
    assert isinstance(broken, Invalid) and "handler bug" in broken.error
    assert bus.query(JACOBIAN, request).ok


def test_query_without_a_queryable_returns_none_at_once(bus):
    t0 = time.monotonic()
    assert bus.query(JACOBIAN, example(JacobianRequest), timeout_s=2.0) is None
    assert time.monotonic() - t0 < 1.0


def test_wait_alive_sees_a_token_and_its_absence(bus, other):
    assert not bus.wait_alive("nobody", 0.3)
    token = other.liveliness_token("someone")
    assert bus.wait_alive("someone", 5.0)
    token.undeclare()


def test_first_copies_hands_on_each_sample_number_of_a_publisher_once():
    from services.bus.typed import FirstCopies

    copies = FirstCopies(window=10)
    assert [copies.first("a", n) for n in (5, 6, 5, 3, 6)] == [True, True, False, True, False]
    assert copies.first("b", 5)                        # another publisher's numbers are its own
    assert [copies.first("a", n) for n in range(7, 40)] == [True] * 33
    assert not copies.first("a", 7)                    # forgotten, but older than the window: still refused
    assert copies.first("a", 30) is False and copies.first("a", 40)
