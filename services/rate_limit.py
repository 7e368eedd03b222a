"""How often a client may ask for something costly (a goal, a reset): a token bucket (pure).

    rate = RateLimit(per_s=1.0, burst=3)
    if not rate.allow(time.monotonic()): refuse, saying why
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class RateLimit:
    """`per_s` requests a second on average, at most `burst` at once."""

    per_s: float
    burst: int
    tokens: float = field(init=False)
    last_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.tokens = float(self.burst)

    def allow(self, now_s: float) -> bool:
        """True (and one request counted) when a request at `now_s` (a monotonic clock, s) is within the rate."""
        if self.last_s is not None:
            self.tokens = min(float(self.burst), self.tokens + (now_s - self.last_s) * self.per_s)
        self.last_s = now_s
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True
