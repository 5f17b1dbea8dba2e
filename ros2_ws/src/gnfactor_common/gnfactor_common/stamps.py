"""builtin_interfaces/Time <-> numbers (duck-typed: any object with sec and nanosec)."""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time


def stamp_ns(stamp: Any) -> int:
    """Return a stamp as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_seconds(stamp: Any) -> float | None:
    """Return a stamp as seconds; None for the zero stamp (not set)."""
    return None if stamp.sec == 0 and stamp.nanosec == 0 else stamp.sec + stamp.nanosec * 1e-9


def time_msg(seconds: float) -> Time:
    """Seconds (>= 0) as a builtin_interfaces/Time, rounded to the nanosecond."""
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
