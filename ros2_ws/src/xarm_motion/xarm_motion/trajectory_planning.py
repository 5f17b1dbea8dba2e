"""Time-optimal, jerk-limited joint motion with Ruckig, sampled into trajectory points (no ROS).

Units: radians, rad/s, rad/s^2, rad/s^3, seconds. Ruckig's intermediate waypoints are never used
(the community build sends them to a cloud service); a path through several joint positions is
chained locally as rest-to-rest segments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory


@dataclass
class JointLimits:
    """Per-joint kinematic limits (one value per joint, or a scalar broadcast to all)."""

    max_velocity: np.ndarray  # rad/s
    max_acceleration: np.ndarray  # rad/s^2
    max_jerk: np.ndarray  # rad/s^3

    @classmethod
    def uniform(
        cls, dof: int, velocity: float = 2.14, acceleration: float = 10.0, jerk: float = 50.0
    ) -> 'JointLimits':
        """Equal limits on every joint (defaults: the xArm MoveIt limits, and a jerk limit)."""
        full = np.full(dof, 1.0)
        return cls(full * velocity, full * acceleration, full * jerk)

    def __post_init__(self) -> None:
        for name in ('max_velocity', 'max_acceleration', 'max_jerk'):
            value = np.asarray(getattr(self, name), float)
            if value.ndim != 1 or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f'{name} must be finite and positive per joint, got {value}')
            setattr(self, name, value)


@dataclass
class SampledTrajectory:
    """Trajectory points at `times` (s from start) with positions, velocities, accelerations."""

    times: np.ndarray  # [N] seconds, starting at 0 and ending at `duration`
    positions: np.ndarray  # [N, dof] rad
    velocities: np.ndarray  # [N, dof] rad/s
    accelerations: np.ndarray  # [N, dof] rad/s^2

    @property
    def duration(self) -> float:
        """Seconds from the first point to the last."""
        return float(self.times[-1]) if len(self.times) else 0.0


class JointMotionPlanner:
    """Plans rest-to-rest motions through joint positions with one reusable Ruckig instance."""

    def __init__(self, limits: JointLimits) -> None:
        self.limits = limits
        self.dof = len(limits.max_velocity)
        self._otg = Ruckig(self.dof)
        self._inp = InputParameter(self.dof)
        self._inp.max_velocity = limits.max_velocity
        self._inp.max_acceleration = limits.max_acceleration
        self._inp.max_jerk = limits.max_jerk

    def segment(self, start: Sequence[float], goal: Sequence[float]) -> Trajectory:
        """Plan the time-optimal rest-to-rest Ruckig trajectory from `start` to `goal` (rad)."""
        inp = self._inp
        inp.current_position = list(map(float, start))
        inp.current_velocity = [0.0] * self.dof
        inp.current_acceleration = [0.0] * self.dof
        inp.target_position = list(map(float, goal))
        inp.target_velocity = [0.0] * self.dof
        inp.target_acceleration = [0.0] * self.dof
        trajectory = Trajectory(self.dof)
        result = self._otg.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f'Ruckig could not plan {list(start)} -> {list(goal)}: {result}')
        return trajectory

    def plan(self, waypoints: Sequence[Sequence[float]], dt: float = 0.01) -> SampledTrajectory:
        """Chain rest-to-rest segments through `waypoints` (first = current joints) and sample.

        Samples every `dt` seconds within each segment and always includes each segment's end,
        so the trajectory ends exactly at the last waypoint, at rest.
        """
        if len(waypoints) < 2:
            raise ValueError('a motion needs at least a start and a goal')
        times, pos, vel, acc = (
            [0.0],
            [np.asarray(waypoints[0], float)],
            [np.zeros(self.dof)],
            [np.zeros(self.dof)],
        )
        t0 = 0.0
        for start, goal in zip(waypoints[:-1], waypoints[1:]):
            trajectory = self.segment(start, goal)
            duration = trajectory.duration
            if duration < 1e-6:
                continue  # already there: no zero-length step in time
            local = np.arange(dt, duration, dt)
            if len(local) and duration - local[-1] < 0.25 * dt:
                local = local[:-1]  # avoid a near-duplicate point just before the end
            for t in (*local, duration):
                p, v, a = trajectory.at_time(float(t))
                times.append(t0 + float(t))
                pos.append(p)
                vel.append(v)
                acc.append(a)
            # The end of each segment is at rest by construction; make it exact.
            vel[-1] = np.zeros(self.dof)
            acc[-1] = np.zeros(self.dof)
            pos[-1] = np.asarray(goal, float)
            t0 += duration
        return SampledTrajectory(
            np.asarray(times),
            np.asarray(pos, float),
            np.asarray(vel, float),
            np.asarray(acc, float),
        )
