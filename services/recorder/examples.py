"""Publish example messages on every key: a smoke test of a stack or of a recording.

    dlo record examples --count 20 --wait-for recorder
"""

from __future__ import annotations

import time
from collections import Counter

from schemas.examples import concrete_suffix, example
from schemas.keys import ALL_KEYS
from services.bus.typed import Bus


def publish_examples(bus: Bus, count: int, *, rate_hz: float = 0.0, wait_for: str | None = None,
                     timeout_s: float = 10.0) -> Counter[str]:
    """Put `count` examples on each key of ALL_KEYS (blocking congestion control, nothing dropped).

    With `wait_for`, first wait for that service's liveliness token and for every key to have a subscriber.
    `rate_hz` > 0 paces the rounds (one example per key per round); 0 publishes as fast as possible.
    """
    publishers = [bus.publisher(f"dlo/{bus.rig}/{concrete_suffix(k)}", k.message) for k in ALL_KEYS]
    if wait_for is not None:
        if not bus.wait_alive(wait_for, timeout_s):
            raise TimeoutError(f"service {wait_for!r} did not come up within {timeout_s} s")
        for pub in publishers:
            if not pub.wait_matched(timeout_s):
                raise TimeoutError(f"no subscriber on {pub.key} within {timeout_s} s")
    sent: Counter[str] = Counter()
    start = time.monotonic()
    for i in range(count):
        for pub in publishers:
            pub.put(example(pub.model, i))
            sent[pub.key] += 1
        if rate_hz > 0:
            time.sleep(max(0.0, start + (i + 1) / rate_hz - time.monotonic()))
    return sent
