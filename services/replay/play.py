"""Put recorded messages back onto the bus with their recorded timing (`dlo replay play`, like `ros2 bag play`).

    plan = PlayPlan(rig="replay", rate=2.0, pattern="robot/**")
    counts = play(session, ["runs/rec"], plan, stop)          # Counter {key put: messages}

The payloads go out as recorded (the JSON bytes), under `plan.rig` if given (dlo/<recorded rig>/... becomes
dlo/<rig>/...); a payload the recorder kept as invalid (topic invalid/<key>) goes out as the bytes it
received, on its key. Every put blocks rather than drops, so a subscriber gets every message, in order.

Onto a rig that is running (a service's liveliness token is there), the keys its loop acts on (commands,
states, features, goals, home, reset, the Jacobian context and pushes: schemas.keys.ACTING_KEYS) are refused
unless allowed by name (`refused_on_live`): a recording played by mistake must not move a robot or steer a controller.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import zenoh

from schemas.keys import ACTING_KEYS
from services.recorder.reader import Repeats, unique_messages
from services.recorder.records import INVALID_PREFIX


@dataclass(frozen=True)
class PlayPlan:
    rig: str | None = None
    """put under dlo/<rig>/...; None: the recorded rig"""
    rate: float = 1.0
    """× the recorded speed; 0: as fast as the bus takes them"""
    pattern: str = "**"
    """key expression of the recorded keys to put; one not starting with dlo/ is taken under any rig (dlo/*/...)"""
    loop: bool = False


def key_pattern(pattern: str) -> zenoh.KeyExpr:
    """The key expression of `--topics`: as given when it starts with dlo/, else under any rig."""
    return zenoh.KeyExpr(pattern if pattern.startswith("dlo/") else f"dlo/*/{pattern}")


def on_rig(key: str, rig: str | None) -> str:
    """dlo/<recorded rig>/<rest> as dlo/<rig>/<rest> (other keys, and rig None: unchanged)."""
    parts = key.split("/", 2)
    if rig is None or len(parts) < 3 or parts[0] != "dlo":
        return key
    return f"dlo/{rig}/{parts[2]}"


def rig_of(key: str) -> str | None:
    parts = key.split("/", 2)
    return parts[1] if len(parts) == 3 and parts[0] == "dlo" else None


def refused_on_live(keys: set[str], live_rigs: set[str], allowed: set[str]) -> list[str]:
    """Of the keys to be put, those a running rig's loop acts on (on a rig of `live_rigs`, a suffix of
    ACTING_KEYS) and not `allowed` (by suffix, e.g. robot/command), sorted."""
    acting = {k.suffix for k in ACTING_KEYS}
    return sorted(k for k in keys if rig_of(k) in live_rigs and k.split("/", 2)[2] in acting - allowed)


def planned_keys(paths: Iterable[str | Path], plan: PlayPlan) -> set[str]:
    """The keys a play of `paths` with `plan` puts on."""
    wanted = key_pattern(plan.pattern)
    return {on_rig(topic, plan.rig) for topic, _, _ in recorded_puts(paths) if wanted.intersects(zenoh.KeyExpr(topic))}


def recorded_puts(paths: Iterable[str | Path]) -> Iterator[tuple[str, int, bytes]]:
    """(key, log time in ns, payload) of every recorded message, in the order written, each once (the paths are
    one recording); invalid payloads as received."""
    repeats = Repeats()
    for path in paths:
        for channel, message in unique_messages(path, repeats=repeats):
            topic, data = channel.topic, message.data
            if topic.startswith(INVALID_PREFIX):
                try:
                    record = json.loads(data)
                    topic, data = record["key"], base64.b64decode(record["payload_b64"])
                except (ValueError, KeyError):
                    continue
            yield topic, message.log_time, data


def play(session: zenoh.Session, paths: list[str | Path], plan: PlayPlan, stop: threading.Event,
         on_put=lambda key: None) -> Counter[str]:
    """Put the recording (again and again with plan.loop) until it ends or `stop` is set; the messages put per key."""
    wanted = key_pattern(plan.pattern)
    publishers: dict[str, zenoh.Publisher] = {}
    counts: Counter[str] = Counter()
    try:
        while not stop.is_set():
            first_ns = start = None
            for topic, log_time_ns, data in recorded_puts(paths):
                if stop.is_set():
                    break
                if not wanted.intersects(zenoh.KeyExpr(topic)):
                    continue
                if first_ns is None:
                    first_ns, start = log_time_ns, time.monotonic()
                if plan.rate > 0:
                    delay = start + (log_time_ns - first_ns) / 1e9 / plan.rate - time.monotonic()
                    if delay > 0 and stop.wait(delay):
                        break
                key = on_rig(topic, plan.rig)
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                pub.put(data)
                counts[key] += 1
                on_put(key)
            if not plan.loop or first_ns is None:
                break
    finally:
        for pub in publishers.values():
            pub.undeclare()
    return counts
