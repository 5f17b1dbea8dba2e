"""The last line of defence of a node's callbacks (no ROS): an exception is logged, never fatal.

rclpy lets an exception raised in a subscription, service or timer callback escape `spin`, and
the process ends: one malformed message would take the node down. Every node of this project
checks its inputs with specific, clear refusals first; `CallbackGuard` only catches what those
checks missed (a bug, an input nobody foresaw): it logs the exception with where it happened
(topic or service) and its traceback, throttled per place and exception type, counts it, drops
that one message and lets the node go on. A guarded service callback answers failure with the
reason instead of leaving its client without a reply.
"""

from __future__ import annotations

import functools
import time
import traceback
from collections import Counter
from typing import Any, Callable

from .throttle import LogThrottle


class CallbackGuard:
    """Wraps callbacks so that an exception is logged (throttled), counted and swallowed.

    log_error: called with one text per report (e.g. a node logger's ``error``);
    period: seconds between reports of the same (place, exception type).
    """

    def __init__(
        self,
        log_error: Callable[[str], None],
        period: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.log_error = log_error
        self.throttle = LogThrottle(period)
        self.clock = clock
        self.counts: Counter = Counter()  # exceptions caught per place

    @property
    def total(self) -> int:
        """Exceptions caught so far, all places together."""
        return sum(self.counts.values())

    def report(self, where: str, exc: BaseException) -> str:
        """Count and log (throttled) an exception caught in `where`; returns the short reason."""
        self.counts[where] += 1
        reason = f'{type(exc).__name__}: {exc}'
        held = self.throttle.check((where, type(exc).__name__), self.clock())
        if held is not None:
            more = f' ({held} more since the last report)' if held else ''
            trace = ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            self.log_error(
                f'{where}: unexpected error {reason}; this input was dropped, the node '
                f'keeps running{more}\n{trace}'
            )
        return reason

    def wrap(self, where: str, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Return `callback` made never to raise (an exception is reported, the call gives None)."""

        @functools.wraps(callback)
        def guarded(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception as exc:  # noqa: BLE001 - the point of this class
                self.report(where, exc)
                return None

        return guarded

    def wrap_service(
        self, where: str, callback: Callable[[Any, Any], Any]
    ) -> Callable[[Any, Any], Any]:
        """Return a service callback that always answers.

        On an exception, it answers with the response it was given, with ``success = False`` and
        ``message`` saying why (for Trigger-like responses).
        """

        @functools.wraps(callback)
        def guarded(request: Any, response: Any) -> Any:
            try:
                return callback(request, response)
            except Exception as exc:  # noqa: BLE001
                reason = self.report(where, exc)
                if hasattr(response, 'success'):
                    response.success = False
                if hasattr(response, 'message'):
                    response.message = f'internal error in {where}: {reason}'
                return response

        return guarded
