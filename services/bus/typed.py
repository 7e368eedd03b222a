"""Typed publish / subscribe / query over a Zenoh session: messages in, JSON bytes on the wire.

Nothing that arrives can raise out of a callback: a payload that does not decode or validate becomes an
`Invalid` that is handed to `on_invalid` (logged by default).

Every typed publisher is a Zenoh AdvancedPublisher: it keeps its last `history_samples` samples for late or
restarted subscribers (the recorder) and sends heartbeats so they can detect and recover what they missed.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable, Generic, TypeVar

import zenoh
from pydantic import ValidationError
from zenoh.ext import (CacheConfig, HistoryConfig, Miss, MissDetectionConfig, RecoveryConfig, declare_advanced_publisher,
                       declare_advanced_subscriber)

from schemas.base import Message
from schemas.keys import Key, alive_key, health_key
from schemas.messages import ServiceHealth

log = logging.getLogger("dlo.bus")
HISTORY_SAMPLES = 100
"""Samples each publisher keeps for subscribers that missed them: 10 s of a 10 Hz topic."""
HEARTBEAT_S = 0.5
"""How often a publisher announces its last sequence number, so a subscriber notices a lost tail, s."""
M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)
JSON = zenoh.Encoding.APPLICATION_JSON
LOOP_PRIORITY = zenoh.Priority.INTERACTIVE_HIGH
"""The priority of the loop's keys (Key.loop) and of the Jacobian query (its reply follows it)."""


@dataclass(frozen=True)
class Invalid:
    """A payload that failed to decode: where it came from, why, and the bytes themselves."""

    key: str
    error: str
    payload: bytes
    too_large: bool = False
    """longer than its message may be: not parsed at all (do not try to read anything from it either)"""


def decode(model: type[M], payload: bytes, key: str = "") -> M | Invalid:
    """The message, or why not; a payload longer than `model.max_json_bytes` is refused before it is parsed."""
    if len(payload) > model.max_json_bytes:
        return Invalid(key, f"{model.__name__}: {len(payload)} bytes, more than the {model.max_json_bytes} it may "
                            f"have: not parsed", payload, too_large=True)
    try:
        return model.model_validate_json(payload)
    except ValidationError as e:
        first = e.errors()[0] if e.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()))
        return Invalid(key, f"{model.__name__}: {where + ': ' if where else ''}{first.get('msg', str(e))}", payload)
    except Exception as e:  # noqa: BLE001 - bytes from the network may break a decoder in any way
        return Invalid(key, f"{model.__name__}: {type(e).__name__}: {e}", payload)


def _log_invalid(bad: Invalid) -> None:
    log.warning("invalid message on %s: %s", bad.key, bad.error)


def _key_str(key: Key | str, rig: str) -> str:
    return key.on(rig) if isinstance(key, Key) else key


class FirstCopies:
    """Which sample numbers of each publisher were handed on already (the newest `window` of them)."""

    def __init__(self, window: int):
        self.window = window
        self._seen: dict[str, tuple[int, set[int]]] = {}  # source: (its newest number, the numbers seen)
        self._lock = threading.Lock()  # the subscriber's and the queries' callbacks run on Zenoh's threads

    def first(self, source: str, sn: int) -> bool:
        """True the first time (`source`, `sn`) comes; False for a copy (or one older than the window)."""
        with self._lock:
            newest, seen = self._seen.get(source, (sn, set()))
            if sn in seen or sn <= newest - self.window:
                return False
            seen.add(sn)
            newest = max(newest, sn)
            if len(seen) > 2 * self.window:
                seen = {n for n in seen if n > newest - self.window}
            self._seen[source] = (newest, seen)
            return True


class HistorySubscription:
    """Bus.subscribe_history's advanced subscriber, and the asking of each publisher found for its history."""

    def __init__(self, session: zenoh.Session, on_reply: Callable[[zenoh.Reply], None]):
        self.session, self.on_reply = session, on_reply
        self.subscriber = self.detector = None
        self._asking = threading.Lock()  # undeclare waits for a query being sent: the session may close next
        self._closed = False

    def ask(self, token: zenoh.Sample) -> None:
        """A publisher's detection token appeared: query its cache (it answers with the samples' own keys)."""
        if token.kind != zenoh.SampleKind.PUT:
            return
        with self._asking:
            if not self._closed:
                self.session.get(str(token.key_expr), self.on_reply, target=zenoh.QueryTarget.ALL,
                                 consolidation=zenoh.ConsolidationMode.NONE, accept_replies=zenoh.ReplyKeyExpr.ANY)

    def undeclare(self) -> None:
        with self._asking:
            self._closed = True
        self.detector.undeclare()
        self.subscriber.undeclare()


class TypedPublisher(Generic[M]):
    def __init__(self, session: zenoh.Session, key: str, model: type[M], block: bool, history_samples: int,
                 priority: zenoh.Priority = zenoh.Priority.DEFAULT):
        self.key = key
        self.model = model
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = declare_advanced_publisher(session, key, encoding=JSON, congestion_control=cc, priority=priority,
                                               cache=CacheConfig(max_samples=history_samples),
                                               sample_miss_detection=MissDetectionConfig(heartbeat=HEARTBEAT_S),
                                               publisher_detection=True)
        self._matching = session.declare_publisher(key)  # never puts: an AdvancedPublisher has no matching status

    def put(self, message: M) -> None:
        if not isinstance(message, self.model):
            raise TypeError(f"{self.key} carries {self.model.__name__}, not {type(message).__name__}")
        self._pub.put(message.to_json_bytes())

    def wait_matched(self, timeout_s: float) -> bool:
        """True once some subscriber matches this key (False after `timeout_s`): what is put now arrives."""
        deadline = time.monotonic() + timeout_s
        while not self._matching.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True

    def undeclare(self) -> None:
        self._matching.undeclare()
        self._pub.undeclare()


class Latest(Generic[M]):
    """Keeps the newest valid message of a key (and when it arrived); wait() blocks for a newer one."""

    def __init__(self):
        self._cond = threading.Condition()
        self.value: M | None = None
        self.count = 0
        self.received_mono_s: float | None = None

    def _set(self, message: M) -> None:
        with self._cond:
            self.value = message
            self.count += 1
            self.received_mono_s = time.monotonic()
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[M], bool], timeout_s: float) -> M | None:
        """The newest message once it satisfies `predicate`, or None after `timeout_s`."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self.value is not None and predicate(self.value), timeout_s)
            return self.value if ok else None


class Bus:
    """A session with typed helpers, bound to one rig namespace."""

    def __init__(self, session: zenoh.Session, rig: str, history_samples: int = HISTORY_SAMPLES):
        self.session = session
        self.rig = rig
        self.history_samples = history_samples
        self._declared: list = []
        self._health: dict[str, TypedPublisher] = {}  # per service: kept, so a late subscriber gets its history
        self._health_lock = threading.Lock()

    def key(self, key: Key | str) -> str:
        return _key_str(key, self.rig)

    def publisher(self, key: Key, model: type[M] | None = None, *, block: bool | None = None) -> TypedPublisher[M]:
        """`block` waits rather than drops under congestion: nothing accepted is lost. By default a key's
        publisher blocks unless the key is real-time (`Key.realtime`): a slow subscriber then loses samples
        (it may recover them from the publisher's history) instead of stalling the publisher's loop."""
        if block is None:
            block = not getattr(key, "realtime", False)
        priority = LOOP_PRIORITY if getattr(key, "loop", False) else zenoh.Priority.DEFAULT
        pub = TypedPublisher(self.session, self.key(key), model or key.message, block, self.history_samples, priority)
        self._declared.append(pub)
        return pub

    def put(self, key: Key | str, message: Message, *, block: bool = True) -> None:
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.session.put(self.key(key), message.to_json_bytes(), encoding=JSON, congestion_control=cc)

    def subscribe(self, key: Key | str, on_message: Callable[[M], None], *, model: type[M] | None = None,
                  on_invalid: Callable[[Invalid], None] = _log_invalid):
        """Call `on_message` with each valid message on `key`, `on_invalid` with each bad payload."""
        model = model or key.message  # type: ignore[union-attr]

        def handler(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            msg = decode(model, sample.payload.to_bytes(), k)
            try:
                (on_invalid if isinstance(msg, Invalid) else on_message)(msg)
            except Exception:  # a callback must never take the subscriber down
                log.exception("handler for %s failed", k)

        sub = self.session.declare_subscriber(self.key(key), handler)
        self._declared.append(sub)
        return sub

    def subscribe_raw(self, key: Key | str, on_sample: Callable[[zenoh.Sample], None]):
        """Call `on_sample` with every sample on `key` (a key expression; wildcards allowed), undecoded.
        Keep `on_sample` cheap: it runs on Zenoh's receive thread."""

        def handler(sample: zenoh.Sample) -> None:
            try:
                on_sample(sample)
            except Exception:  # a callback must never take the subscriber down
                log.exception("raw handler for %s failed", sample.key_expr)

        sub = self.session.declare_subscriber(self.key(key), handler)
        self._declared.append(sub)
        return sub

    def subscribe_history(self, key: Key | str, on_sample: Callable[[zenoh.Sample], None],
                          on_miss: Callable[[Miss], None]):
        """As `subscribe_raw`, and also every sample the publishers still keep when this subscriber starts,
        when a publisher appears, and after a gap (a bus outage, a congested link), each publisher's in order.
        `on_miss` gets the count of samples given up on (it may come before or after the next sample)."""

        copies = FirstCopies(2 * self.history_samples)

        def handler(sample: zenoh.Sample) -> None:
            info = sample.source_info
            if info is not None and info.source_sn is not None and not copies.first(str(info.source_id), info.source_sn):
                return
            try:
                on_sample(sample)
            except Exception:  # a callback must never take the subscriber down
                log.exception("history handler for %s failed", sample.key_expr)

        def miss_handler(miss: Miss) -> None:
            try:
                on_miss(miss)
            except Exception:  # a callback must never take the subscriber down
                log.exception("miss handler for %s failed", miss.source)

        subscribed = zenoh.KeyExpr(self.key(key))

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None and subscribed.intersects(reply.ok.key_expr):
                handler(reply.ok)

        subscription = HistorySubscription(self.session, on_reply)
        sub = declare_advanced_subscriber(self.session, self.key(key), handler,
                                          history=HistoryConfig(detect_late_publishers=True),
                                          recovery=RecoveryConfig(heartbeat=True), subscriber_detection=True)
        sub.sample_miss_listener(miss_handler)
        # Zenoh 1.x delivers a live sample of a publisher it found late (its query of that publisher's history
        # still under way) at once, and then drops the history older than it: a restarted recorder lost its
        # predecessor's unflushed samples that way in about one start in ten. So each publisher found is also
        # asked for its history here, and what arrives both ways is handed on once.
        subscription.subscriber = sub
        subscription.detector = self.session.liveliness().declare_subscriber(f"{self.key(key)}/@adv/pub/**",
                                                                              subscription.ask, history=True)
        self._declared.append(subscription)
        return subscription

    def latest(self, key: Key | str, *, model: type[M] | None = None,
               on_invalid: Callable[[Invalid], None] = _log_invalid,
               also: Callable[[M], None] | None = None) -> Latest[M]:
        """The newest message of `key`; `also` is called with each one first, so what it keeps is there by the
        time a waiter on the box wakes (one subscriber: two would race)."""
        box: Latest[M] = Latest()

        def take(message: M) -> None:
            also(message)
            box._set(message)

        self.subscribe(key, box._set if also is None else take, model=model, on_invalid=on_invalid)
        return box

    def queryable(self, key: Key, handler: Callable[[M | Invalid], R],
                  after: Callable[[M | Invalid, R], None] | None = None):
        """Serve `key`: `handler` turns each request (or its decoding failure) into a reply message; `after`
        gets both once the reply is on its way (logging there does not delay the one who asked)."""
        request_model = key.message
        k = self.key(key)

        def on_query(query: zenoh.Query) -> None:
            with query:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                request = decode(request_model, payload, k)
                try:
                    reply = handler(request)
                except Exception as e:  # noqa: BLE001 - answer with the error, never crash the service
                    log.exception("query handler for %s failed", k)
                    query.reply_err(f"{type(e).__name__}: {e}".encode(), encoding=zenoh.Encoding.TEXT_PLAIN)
                    return
                query.reply(k, reply.to_json_bytes(), encoding=JSON)
            if after is not None:
                try:
                    after(request, reply)
                except Exception:  # noqa: BLE001 - never take the queryable down
                    log.exception("after-reply hook for %s failed", k)

        q = self.session.declare_queryable(k, on_query)
        self._declared.append(q)
        return q

    def query(self, key: Key, request: Message, *, reply_model: type[R] | None = None,
              timeout_s: float = 1.0) -> R | Invalid | None:
        """One request, the first reply: a message, an Invalid (error reply or bad payload), or None (no replier).

        No consolidation: the first reply is handed over as it arrives (with Zenoh's default, a raw chain of
        the control loop's shape took 1.9 ms at p50 and 5 ms at p99 instead of 0.8 and 1.8: bench_controller)."""
        reply_model = reply_model or key.reply
        k = self.key(key)
        replies = self.session.get(k, payload=request.to_json_bytes(), encoding=JSON, timeout=timeout_s,
                                   consolidation=zenoh.ConsolidationMode.NONE,
                                   priority=LOOP_PRIORITY if key.loop else zenoh.Priority.DEFAULT)
        for reply in replies:
            if reply.ok is not None:
                return decode(reply_model, reply.ok.payload.to_bytes(), k)
            return Invalid(k, reply.err.payload.to_bytes().decode(errors="replace"), b"")
        return None

    def health(self, service: str, state: str, detail: str = "", settings: dict | None = None) -> None:
        """Put `service`'s health through a publisher that keeps its history: what a service announced when it
        started running (its settings) reaches a subscriber that comes later (the controller reads robot_io's
        limits so)."""
        with self._health_lock:
            if service not in self._health:
                self._health[service] = TypedPublisher(self.session, health_key(service, self.rig), ServiceHealth,
                                                       True, self.history_samples)
                self._declared.append(self._health[service])
            pub = self._health[service]
        pub.put(ServiceHealth(service=service, state=state, detail=detail, pid=os.getpid(), settings=settings))

    def liveliness_token(self, service: str):
        token = self.session.liveliness().declare_token(alive_key(service, self.rig))
        self._declared.append(token)
        return token

    def wait_alive(self, service: str, timeout_s: float) -> bool:
        """True once the liveliness token of `service` (dlo/<rig>/alive/<service>) exists, False after `timeout_s`."""
        seen = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.set()

        sub = self.session.liveliness().declare_subscriber(alive_key(service, self.rig), on_token, history=True)
        try:
            return seen.wait(timeout_s)
        finally:
            sub.undeclare()

    def watch_alive(self, service: str, on_change: Callable[[bool], None]):
        """Call `on_change(True)` when the liveliness token of `service` appears (also one that exists now),
        `on_change(False)` when it vanishes: about 10 ms after its process dies, one lease after it froze."""

        def on_token(sample: zenoh.Sample) -> None:
            try:
                on_change(sample.kind == zenoh.SampleKind.PUT)
            except Exception:  # a callback must never take the subscriber down
                log.exception("liveliness handler for %s failed", service)

        sub = self.session.liveliness().declare_subscriber(alive_key(service, self.rig), on_token, history=True)
        self._declared.append(sub)
        return sub

    def undeclare_all(self) -> None:
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:  # noqa: BLE001 - already gone with its session
                pass
        self._declared.clear()
        with self._health_lock:
            self._health.clear()
