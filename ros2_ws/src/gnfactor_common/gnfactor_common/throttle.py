"""Throttled logging (no ROS; times in seconds): one line per problem per period, with a count.

`LogThrottle` decides; `ThrottledLogger` puts it in front of a node's logger, so that a stream
of the same bad input prints one line per period saying how many were held back.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from typing import Any, Callable, Hashable


class LogThrottle:
    """At most one log line per key per `period` seconds; counts what it held back.

    The key is (topic, problem), so a new kind of problem is always reported at once while a
    stream of the same bad frames prints one line per period. At most `max_keys` keys are
    remembered (the oldest reported is forgotten first), so keys made from input stay bounded.
    """

    def __init__(self, period: float, max_keys: int = 256) -> None:
        self.period = float(period)
        self.max_keys = int(max_keys)
        self._last: dict[Hashable, float] = {}
        self._held: Counter = Counter()

    def check(self, key: Hashable, now: float) -> int | None:
        """None to stay silent, else how many messages of this key were held back since."""
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._held[key] += 1
            return None
        self._last.pop(key, None)
        self._last[key] = now  # insertion order = report order
        while len(self._last) > self.max_keys:
            oldest = next(iter(self._last))
            del self._last[oldest]
            self._held.pop(oldest, None)
        return self._held.pop(key, 0)


def problem_key(text: str) -> str:
    """Return a log-throttle key for a refusal text, cut to 60 characters.

    The text without its numbers, quoted strings and bracketed lists (which carry the input's
    values).
    """
    return re.sub(r"[-+]?\d[\d.eE+-]*|'[^']*'|\[[^\]]*\]", '#', text)[:60]


class ThrottledLogger:
    """`log(key, text, level)` through `logger`, at most once per key per `period` s.

    `logger` is an rclpy logger or anything with debug/info/warn/error methods; a repeat after a
    silence says how many lines it held back.
    """

    def __init__(
        self, logger: Any, period: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.logger = logger
        self.throttle = LogThrottle(period)
        self.clock = clock

    def log(self, key: Hashable, text: str, level: str = 'warn') -> bool:
        """Log `text` at `level` unless `key` was logged within the period; True if logged."""
        held = self.throttle.check(key, self.clock())
        if held is None:
            return False
        line = text + (f' ({held} more since the last report)' if held else '')
        # rclpy fixes one severity per call site (file and line): one call per level.
        if level == 'error':
            self.logger.error(line)
        elif level == 'warn':
            self.logger.warn(line)
        elif level == 'info':
            self.logger.info(line)
        else:
            raise ValueError(f"level must be 'error', 'warn' or 'info', got {level!r}")
        return True
