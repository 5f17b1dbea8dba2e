"""Stamp matching and rate limiting for camera streams (no ROS; stamps are integer nanoseconds).

`StampMatcher` pairs colour with depth per camera, and again the cameras' pairs with each other
when several cameras are fused. Streams are assumed in stamp order (as a driver or the sim
publishes them); a stamp that goes back (a replayed bag, a sim reset) starts the matcher afresh.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Sequence


class StampMatcher:
    """Groups one message per stream whose stamps lie within `tolerance_ns` of each other.

    A set is formed as soon as every stream has a message within the tolerance of the latest
    of the oldest queued messages (the reference); per stream the message closest to the
    reference is taken. Messages that can no longer be part of a set (older than the
    reference minus the tolerance, or beyond `max_queue` per stream) are dropped and counted
    in `dropped[stream]`.
    """

    def __init__(self, streams: int, tolerance_ns: int, max_queue: int = 8) -> None:
        if streams < 1 or tolerance_ns < 0 or max_queue < 1:
            raise ValueError('StampMatcher needs streams >= 1, tolerance_ns >= 0, max_queue >= 1')
        self.tolerance_ns = int(tolerance_ns)
        self.max_queue = int(max_queue)
        self._queues: list[deque] = [deque() for _ in range(streams)]
        self.dropped = [0] * streams
        self.restarts = 0

    def push(self, stream: int, stamp_ns: int, item: Any) -> tuple[list[int], list[Any]] | None:
        """Add a message; return (stamps, items), one per stream, when it completes a set."""
        queue = self._queues[stream]
        if queue and stamp_ns < queue[-1][0]:
            self.restart()
        queue.append((int(stamp_ns), item))
        if len(queue) > self.max_queue:
            queue.popleft()
            self.dropped[stream] += 1
        return self._match()

    def restart(self) -> None:
        """Forget every queued message (counted as dropped), e.g. after time went back."""
        for s, queue in enumerate(self._queues):
            self.dropped[s] += len(queue)
            queue.clear()
        self.restarts += 1

    def _match(self) -> tuple[list[int], list[Any]] | None:
        queues = self._queues
        while all(queues):
            reference = max(q[0][0] for q in queues)
            for s, q in enumerate(queues):
                while q and q[0][0] < reference - self.tolerance_ns:
                    q.popleft()
                    self.dropped[s] += 1
            if not all(queues):
                return None
            if max(q[0][0] for q in queues) != reference:
                continue  # a newer head took the lead: match against it instead
            stamps, items = [], []
            for s, q in enumerate(queues):
                best = min(range(len(q)), key=lambda i: abs(q[i][0] - reference))
                for _ in range(best):
                    q.popleft()
                    self.dropped[s] += 1
                stamp, item = q.popleft()
                stamps.append(stamp)
                items.append(item)
            return stamps, items
        return None

    def pending(self) -> list[int]:
        """Messages queued per stream."""
        return [len(q) for q in self._queues]


class RateLimiter:
    """Passes at most `max_rate` frames per second of stamp time (0 or less: all frames).

    A frame passes when its stamp is at least 0.9 / max_rate after the last one passed (the
    10 % slack keeps a 30 Hz stream limited to 15 Hz at 15 Hz despite stamp jitter), or when
    the stamp went back.
    """

    def __init__(self, max_rate: float) -> None:
        self.period_ns = int(0.9e9 / max_rate) if max_rate > 0 else 0
        self._last: int | None = None

    def allow(self, stamp_ns: int) -> bool:
        """Return True if a frame stamped `stamp_ns` should be processed (and remember it)."""
        if (
            self.period_ns
            and self._last is not None
            and 0 <= stamp_ns - self._last < self.period_ns
        ):
            return False
        self._last = int(stamp_ns)
        return True


def stamp_ns(sec: int, nanosec: int) -> int:
    """builtin_interfaces/Time fields to integer nanoseconds."""
    return int(sec) * 1_000_000_000 + int(nanosec)


def spread_ns(stamps: Sequence[int]) -> int:
    """Largest minus smallest stamp of a set (ns)."""
    return max(stamps) - min(stamps) if stamps else 0
