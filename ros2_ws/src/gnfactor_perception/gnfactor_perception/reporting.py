"""The voxelizer's diagnostics counters and the DiagnosticStatus levels (no ROS).

VoxelizerStats counts the frames in, out and dropped (with why) and the processing time (in
seconds), and turns each period into one /diagnostics status (level, message, key-values).
OK, WARN and ERROR are diagnostic_msgs/DiagnosticStatus's levels (act reports with them too).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

# DiagnosticStatus levels (diagnostic_msgs/DiagnosticStatus).
OK, WARN, ERROR = 0, 1, 2


@dataclass
class VoxelizerStats:
    """Frames in, out and dropped (with why), processing time: what /diagnostics reports."""

    frames_in: Counter = field(default_factory=Counter)  # per input topic
    dropped: Counter = field(default_factory=Counter)  # per reason
    frames_out: int = 0
    last_cells: int = 0
    last_error: str = ''
    _times: list = field(default_factory=list)
    _period_in: int = 0
    _period_out: int = 0
    _period_bad: int = 0
    total_processing: float = 0.0
    max_processing: float = 0.0

    def received(self, topic: str) -> None:
        """One message arrived on `topic`."""
        self.frames_in[topic] += 1
        self._period_in += 1

    def drop(self, reason: str, count: int = 1, error: str = '') -> None:
        """`count` frames were not published because of `reason` (a short key)."""
        if count > 0:
            self.dropped[reason] += count
            if reason.startswith('bad_'):
                self._period_bad += count
        if error:
            self.last_error = error

    def published(self, seconds: float, cells: int) -> None:
        """Count a cloud of `cells` occupied cells that went out after `seconds` of processing."""
        self.frames_out += 1
        self._period_out += 1
        self.last_cells = cells
        self._times.append(seconds)
        self.total_processing += seconds
        self.max_processing = max(self.max_processing, seconds)

    def report(self, extra: dict[str, str]) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, key-values) for one DiagnosticStatus; starts a new period.

        WARN when frames came in but no cloud has gone out during the period, or frames were
        dropped for bad input (reasons starting with 'bad_'); `extra` (bounds, grid size, ...)
        is appended as given.
        """
        times = self._times
        if self._period_out:
            mean = 1e3 * sum(times) / len(times)
            level, message = OK, f'{self._period_out} clouds, {mean:.1f} ms each'
        elif self._period_in:
            level, message = WARN, 'frames arrive but no cloud is published'
        else:
            level, message = OK, 'waiting for camera frames'
        if self._period_bad:
            level = WARN
            message += f'; {self._period_bad} bad frames, last error: {self.last_error}'
        values = [(f'frames_in {topic}', str(n)) for topic, n in sorted(self.frames_in.items())]
        values += [('frames_out', str(self.frames_out))]
        values += [(f'dropped {reason}', str(n)) for reason, n in sorted(self.dropped.items())]
        values += [
            ('dropped total', str(sum(self.dropped.values()))),
            (
                'processing_ms last period mean',
                f'{1e3 * sum(times) / len(times):.3f}' if times else 'n/a',
            ),
            ('processing_ms last period max', f'{1e3 * max(times):.3f}' if times else 'n/a'),
            ('processing_ms max', f'{1e3 * self.max_processing:.3f}'),
            ('occupied_cells last', str(self.last_cells)),
            ('last_error', self.last_error or 'none'),
        ]
        values += list(extra.items())
        self._times = []
        self._period_in = self._period_out = self._period_bad = 0
        return level, message, values
