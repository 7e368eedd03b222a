"""Which samples a recording misses, per publisher, from the sequence numbers it received (pure, no I/O).

The advanced subscriber delivers each publisher's samples in order, after recovering what it can from the
publisher's history; what it gives up on it reports as a miss (a count, no numbers) and skips. So a jump in
a publisher's sequence numbers is a gap with exact numbers; a reported miss that no jump explains within
`settle_s` (a lost tail: no later sample came) is a gap after the last number received.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Gap:
    key: str
    source: str
    first_sn: int | None  # None: no sample of this publisher was ever received
    last_sn: int | None
    count: int


@dataclass
class _Publisher:
    key: str = ""
    last_sn: int | None = None
    balance: int = 0  # samples reported missed minus samples seen missing as jumps (either may come first)
    reported_s: float = 0.0  # when the balance last turned positive


@dataclass
class GapTracker:
    settle_s: float = 1.0
    _publishers: dict[str, _Publisher] = field(default_factory=dict)

    def seen(self, source: str, key: str, sn: int) -> Gap | None:
        """A sample `sn` of `source` on `key` arrived; the gap before it, if any."""
        p = self._publishers.setdefault(source, _Publisher())
        p.key = key
        gap = None
        if p.last_sn is not None and sn > p.last_sn + 1:
            gap = Gap(key, source, p.last_sn + 1, sn - 1, sn - 1 - p.last_sn)
            p.balance -= gap.count
        if p.last_sn is None or sn > p.last_sn:
            p.last_sn = sn
        return gap

    def missed(self, source: str, count: int, now_s: float) -> None:
        """The subscriber reported `count` samples of `source` lost for good."""
        p = self._publishers.setdefault(source, _Publisher())
        if p.balance <= 0 < p.balance + count:
            p.reported_s = now_s
        p.balance += count

    def due(self, now_s: float) -> list[Gap]:
        """Reported misses no jump explained within `settle_s`: gaps after the last number received."""
        gaps = []
        for source, p in self._publishers.items():
            if p.balance > 0 and now_s - p.reported_s >= self.settle_s:
                first = None if p.last_sn is None else p.last_sn + 1
                last = None if first is None else first + p.balance - 1
                gaps.append(Gap(p.key, source, first, last, p.balance))
                if last is not None:
                    p.last_sn = last
                p.balance = 0
        return gaps
