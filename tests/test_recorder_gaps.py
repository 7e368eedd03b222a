"""GapTracker: gaps from jumps in a publisher's sequence numbers, and reported misses no jump explains."""

from services.recorder.gaps import Gap, GapTracker


def test_a_jump_is_a_gap_with_its_numbers_whichever_comes_first_jump_or_report():
    for report_first in (True, False):
        t = GapTracker(settle_s=1.0)
        assert [t.seen("p", "k", sn) for sn in range(5)] == [None] * 5
        if report_first:
            t.missed("p", 3, now_s=0.0)
        assert t.seen("p", "k", 8) == Gap("k", "p", 5, 7, 3)
        if not report_first:
            t.missed("p", 3, now_s=0.0)
        assert t.due(now_s=5.0) == []  # the report is explained by the jump: no second record


def test_a_lost_tail_is_a_gap_after_the_last_number_once_settled():
    t = GapTracker(settle_s=1.0)
    for sn in range(3):
        t.seen("p", "k", sn)
    t.missed("p", 4, now_s=10.0)
    assert t.due(now_s=10.5) == []  # a jump may still explain it
    assert t.due(now_s=11.0) == [Gap("k", "p", 3, 6, 4)]
    assert t.due(now_s=20.0) == []
    assert t.seen("p", "k", 7) is None  # the tail was counted once


def test_replayed_history_is_no_gap_and_an_unknown_publisher_has_no_numbers():
    t = GapTracker(settle_s=0.0)
    for sn in (0, 1, 2, 1, 2, 3):  # a restarted subscriber gets the history again
        assert t.seen("p", "k", sn) is None
    t.missed("q", 2, now_s=0.0)
    assert t.due(now_s=0.0) == [Gap("", "q", None, None, 2)]
