"""The rate a costly request (a goal, a reset) is taken at: a burst, then so many a second."""

from services.rate_limit import RateLimit


def test_a_burst_then_the_rate():
    rate = RateLimit(per_s=2.0, burst=3)
    assert [rate.allow(10.0) for _ in range(4)] == [True, True, True, False]
    assert not rate.allow(10.4)  # 0.8 of a request earned back
    assert rate.allow(10.5)  # one whole
    assert not rate.allow(10.5)
    assert [rate.allow(100.0) for _ in range(4)] == [True, True, True, False]  # never more than the burst saved up
