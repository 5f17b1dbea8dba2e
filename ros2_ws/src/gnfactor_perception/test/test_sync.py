"""Pairing colour with depth, fusing cameras by stamp, and the rate limit."""

import pytest

from gnfactor_perception.sync import RateLimiter, StampMatcher, spread_ns, stamp_ns

MS = 1_000_000


def test_equal_and_close_stamps_pair_at_once():
    m = StampMatcher(2, 10 * MS)
    assert m.push(0, 100 * MS, 'c0') is None
    assert m.push(1, 100 * MS, 'd0') == ([100 * MS, 100 * MS], ['c0', 'd0'])
    assert m.push(1, 133 * MS, 'd1') is None
    assert m.push(0, 140 * MS, 'c1') == ([140 * MS, 133 * MS], ['c1', 'd1'])
    assert m.dropped == [0, 0] and m.pending() == [0, 0]


def test_unpaired_frames_are_dropped_and_counted():
    m = StampMatcher(2, 10 * MS)
    m.push(0, 100 * MS, 'c0')
    assert m.push(1, 150 * MS, 'd0') is None  # 50 ms apart: c0 can never pair
    assert m.dropped == [1, 0]
    assert m.push(0, 155 * MS, 'c1') == ([155 * MS, 150 * MS], ['c1', 'd0'])
    # The closest partner wins; the older one that was skipped is counted.
    m.push(1, 200 * MS, 'd1')
    m.push(1, 208 * MS, 'd2')
    assert m.push(0, 209 * MS, 'c2') == ([209 * MS, 208 * MS], ['c2', 'd2'])
    assert m.dropped == [1, 1]


def test_queue_limit_and_time_going_back():
    m = StampMatcher(2, 1 * MS, max_queue=3)
    for t in range(5):
        m.push(0, t * 100 * MS, t)
    assert m.pending() == [3, 0] and m.dropped == [2, 0]
    m.push(0, 50 * MS, 'back')  # earlier than the newest: start afresh
    assert m.pending() == [1, 0] and m.dropped == [5, 0] and m.restarts == 1
    assert m.push(1, 50 * MS, 'd') == ([50 * MS, 50 * MS], ['back', 'd'])


def test_three_streams_form_a_set_within_tolerance():
    m = StampMatcher(3, 20 * MS)
    assert m.push(0, 1000 * MS, 'a') is None
    assert m.push(1, 1025 * MS, 'b') is None
    assert m.push(2, 1040 * MS, 'late') is None  # a is now too old for any set with 'late'
    assert m.dropped == [1, 0, 0]
    stamps, items = m.push(0, 1033 * MS, 'a2')
    assert items == ['a2', 'b', 'late'] and spread_ns(stamps) <= 20 * MS
    assert spread_ns([5, 9, 7]) == 4 and stamp_ns(2, 5) == 2_000_000_005


def test_rate_limiter():
    free = RateLimiter(0.0)
    assert all(free.allow(t * MS) for t in range(0, 100, 10))
    limited = RateLimiter(10.0)  # 30 Hz stamps, 10 Hz out
    passed = [t for t in range(0, 1000, 33) if limited.allow(t * MS)]
    assert passed == [0, 99, 198, 297, 396, 495, 594, 693, 792, 891, 990]
    assert limited.allow(5 * MS)  # time went back: passes, restarts
    assert not limited.allow(50 * MS)
    with pytest.raises(ValueError):
        StampMatcher(0, 1)
