"""JointTrajectory execution with the semantics of the Jazzy JointTrajectoryController (no ROS).

- start_time 0 means "now"; otherwise the trajectory starts at start_time (same clock as `now`).
- A new trajectory replaces the current one.
- Interpolation by the fields given: positions only -> linear, + velocities -> cubic Hermite,
  + accelerations -> quintic. If the first point is later than the start, the segment from the
  current state to it is interpolated the same way.
- An empty trajectory stops: hold the position at the moment it arrived.
Units: radians, rad/s, rad/s^2, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np


@dataclass
class TrajectoryPoint:
    """One point: seconds from the trajectory start, and per-joint values (None = not given)."""

    time_from_start: float
    positions: np.ndarray
    velocities: Optional[np.ndarray] = None
    accelerations: Optional[np.ndarray] = None


class TrajectoryRejected(ValueError):
    """A trajectory message the controller refuses; the message says why."""


def _hermite_quintic(p0, v0, a0, p1, v1, a1, T, s):
    # Quintic with position, velocity and acceleration boundary conditions, evaluated at s in [0, T].
    t = s / T
    h0 = 1 - 10 * t**3 + 15 * t**4 - 6 * t**5
    h1 = t - 6 * t**3 + 8 * t**4 - 3 * t**5
    h2 = 0.5 * t**2 - 1.5 * t**3 + 1.5 * t**4 - 0.5 * t**5
    h3 = 10 * t**3 - 15 * t**4 + 6 * t**5
    h4 = -4 * t**3 + 7 * t**4 - 3 * t**5
    h5 = 0.5 * t**3 - t**4 + 0.5 * t**5
    pos = h0 * p0 + h1 * T * v0 + h2 * T**2 * a0 + h3 * p1 + h4 * T * v1 + h5 * T**2 * a1
    d0 = (-30 * t**2 + 60 * t**3 - 30 * t**4) / T
    d1 = 1 - 18 * t**2 + 32 * t**3 - 15 * t**4
    d2 = (t - 4.5 * t**2 + 6 * t**3 - 2.5 * t**4) * T
    d3 = (30 * t**2 - 60 * t**3 + 30 * t**4) / T
    d4 = -12 * t**2 + 28 * t**3 - 15 * t**4
    d5 = (1.5 * t**2 - 4 * t**3 + 2.5 * t**4) * T
    vel = d0 * p0 + d1 * v0 + d2 * a0 + d3 * p1 + d4 * v1 + d5 * a1
    return pos, vel


def _hermite_cubic(p0, v0, p1, v1, T, s):
    t = s / T
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, \
        t**3 - t**2
    pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
    vel = ((6 * t**2 - 6 * t) * p0 + (3 * t**2 - 4 * t + 1) * T * v0 +
           (-6 * t**2 + 6 * t) * p1 + (3 * t**2 - 2 * t) * T * v1) / T
    return pos, vel


class JointTrajectoryFollower:
    """Holds the active trajectory of one controller and samples its desired state in time."""

    def __init__(self, joint_names: Sequence[str], initial_positions: Sequence[float]) -> None:
        self.joint_names = list(joint_names)
        self._hold = np.asarray(initial_positions, float).copy()
        self._points: list[TrajectoryPoint] = []
        self._start = 0.0
        self._mode = 'linear'

    @property
    def active(self) -> bool:
        """True while a trajectory is set (it keeps holding its last point after the end)."""
        return bool(self._points)

    def hold(self, positions: Sequence[float]) -> None:
        """Drop any trajectory and hold `positions` (rad)."""
        self._points = []
        self._hold = np.asarray(positions, float).copy()

    def set_trajectory(self, joint_names: Sequence[str], points: Sequence[TrajectoryPoint],
                       start_time: float, now: float, current_positions: Sequence[float],
                       current_velocities: Optional[Sequence[float]] = None) -> None:
        """Replace the active trajectory; raise TrajectoryRejected if it cannot be executed.

        `start_time` 0 = now. `current_*` is the measured state, used for the empty message
        (hold it) and for the segment from the start to the first point.
        """
        current = np.asarray(current_positions, float)
        if not points:
            self.hold(current)
            return
        names = list(joint_names)
        unknown = sorted(set(names) - set(self.joint_names))
        if unknown:
            raise TrajectoryRejected(f'unknown joints {unknown} (controller has {self.joint_names})')
        if sorted(names) != sorted(self.joint_names):
            raise TrajectoryRejected(
                f'joint_names {names} must list all of {self.joint_names} exactly once')
        order = [names.index(j) for j in self.joint_names]
        has_vel = all(p.velocities is not None and len(p.velocities) for p in points)
        has_acc = has_vel and all(p.accelerations is not None and len(p.accelerations)
                                  for p in points)
        mode = 'quintic' if has_acc else 'cubic' if has_vel else 'linear'
        reordered: list[TrajectoryPoint] = []
        last_t = -np.inf
        for i, p in enumerate(points):
            if len(p.positions) != len(names):
                raise TrajectoryRejected(f'point {i}: positions missing or of the wrong length')
            for field, values in (('positions', p.positions), ('velocities', p.velocities),
                                  ('accelerations', p.accelerations)):
                if values is not None and len(values) and len(values) != len(names):
                    raise TrajectoryRejected(f'point {i}: {field} has {len(values)} values for '
                                             f'{len(names)} joints')
            values = [np.asarray(p.positions, float)]
            if not np.all(np.isfinite(values[0])):
                raise TrajectoryRejected(f'point {i}: non-finite positions')
            if p.time_from_start <= last_t:
                raise TrajectoryRejected(f'point {i}: time_from_start is not increasing')
            last_t = p.time_from_start
            reordered.append(TrajectoryPoint(
                p.time_from_start, values[0][order],
                np.asarray(p.velocities, float)[order] if has_vel else None,
                np.asarray(p.accelerations, float)[order] if has_acc else None))
        start = now if start_time == 0 else start_time
        if reordered[0].time_from_start > 0:
            v0 = np.zeros_like(current) if current_velocities is None else \
                np.asarray(current_velocities, float)
            reordered.insert(0, TrajectoryPoint(0.0, current, v0 if has_vel else None,
                                                np.zeros_like(current) if has_acc else None))
        self._points, self._start, self._mode = reordered, start, mode

    def sample(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired (positions, velocities) at time `now`."""
        if not self._points:
            return self._hold.copy(), np.zeros_like(self._hold)
        t = now - self._start
        pts = self._points
        if t <= pts[0].time_from_start:
            first = pts[0]
            return first.positions.copy(), np.zeros_like(first.positions)
        if t >= pts[-1].time_from_start:
            last = pts[-1]
            self._hold = last.positions.copy()
            return last.positions.copy(), np.zeros_like(last.positions)
        times = [p.time_from_start for p in pts]
        i = int(np.searchsorted(times, t, side='right')) - 1
        a, b = pts[i], pts[i + 1]
        T, s = b.time_from_start - a.time_from_start, t - a.time_from_start
        if self._mode == 'quintic':
            return _hermite_quintic(a.positions, a.velocities, a.accelerations,
                                    b.positions, b.velocities, b.accelerations, T, s)
        if self._mode == 'cubic':
            return _hermite_cubic(a.positions, a.velocities, b.positions, b.velocities, T, s)
        frac = s / T
        return a.positions + frac * (b.positions - a.positions), (b.positions - a.positions) / T
