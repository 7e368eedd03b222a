"""A subscription's messages kept for a waiting caller: the operator tools and tests wait on it."""

from __future__ import annotations

import threading
import time


class Inbox:
    """Collects messages from a subscription; wait() blocks until one satisfies a predicate."""

    def __init__(self):
        self._cond = threading.Condition()
        self.items: list = []

    def add(self, msg) -> None:
        with self._cond:
            self.items.append(msg)
            self._cond.notify_all()

    def wait(self, predicate, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for item in self.items:
                    if predicate(item):
                        return item
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
