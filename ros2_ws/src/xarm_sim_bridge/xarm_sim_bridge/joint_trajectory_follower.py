"""JointTrajectory execution with the rules of the Jazzy JointTrajectoryController (no ROS).

Acceptance follows `validate_trajectory_msg` in ros2_controllers (jazzy)
joint_trajectory_controller/src/joint_trajectory_controller.cpp, with the xArm controllers'
parameters (xarm_controller/config/xarm6_controllers.yaml: allow_partial_joints_goal and
allow_nonzero_velocity_at_trajectory_end false, no effort interface); a refused message changes
nothing, the running trajectory goes on. The refusal texts are the controller's.
- Refused: joint_names not as many as the controller's joints, or empty, or naming an unknown
  joint; no points ("Empty trajectory received": an empty message does NOT stop the arm in
  ROS 2); a last point with non-zero velocity; a non-zero stamp whose trajectory ends in the
  past; time_from_start not strictly increasing; positions missing or not one per joint;
  velocities or accelerations neither empty nor one per joint; effort given.
- Stricter than the controller (it has no such check; a NaN would reach the hardware): non-finite
  values and positions beyond the joint limits are refused too (the xArm firmware faults on them).
- Accepted: it replaces the running trajectory. header.stamp 0 = start now. The state at receipt
  (position, velocity) is the point before the trajectory, at the moment of receipt
  (Trajectory::set_point_before_trajectory_msg and sample, trajectory.cpp): with a future stamp
  the arm moves from receipt on towards the first point; a stamp in the past with an end in the
  future is sampled where the clock is, so the arm is commanded from wherever that is (a jump;
  the motion nodes never send either).
- Interpolation by the fields given: positions only -> linear, + velocities -> cubic Hermite,
  + accelerations -> quintic.
- After the end it holds the last point.
Units: radians, rad/s, rad/s^2, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

# std::numeric_limits<float>::epsilon(): the controller's "zero" for the last point's velocity.
_FLOAT_EPSILON = float(np.finfo(np.float32).eps)


@dataclass
class TrajectoryPoint:
    """One point: seconds from the trajectory start, and per-joint values (None = not given)."""

    time_from_start: float
    positions: np.ndarray
    velocities: Optional[np.ndarray] = None
    accelerations: Optional[np.ndarray] = None
    effort: Optional[np.ndarray] = None


class TrajectoryRejected(ValueError):
    """A trajectory message the controller refuses; the message says why."""


def _hermite_quintic(p0, v0, a0, p1, v1, a1, T, s):
    # Quintic with position, velocity and acceleration boundary conditions, evaluated at s in
    # [0, T].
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
    h00, h10, h01, h11 = (
        2 * t**3 - 3 * t**2 + 1,
        t**3 - 2 * t**2 + t,
        -2 * t**3 + 3 * t**2,
        t**3 - t**2,
    )
    pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
    vel = (
        (6 * t**2 - 6 * t) * p0
        + (3 * t**2 - 4 * t + 1) * T * v0
        + (-6 * t**2 + 6 * t) * p1
        + (3 * t**2 - 2 * t) * T * v1
    ) / T
    return pos, vel


def _values(field: Optional[Sequence[float]]) -> Optional[np.ndarray]:
    return None if field is None or len(field) == 0 else np.asarray(field, float)


class JointTrajectoryFollower:
    """Holds the active trajectory of one controller and samples its desired state in time.

    `position_limits`: (lower, upper) per joint (rad), or None for no limit check.
    `path_tolerance` / `goal_tolerance` (rad, per joint, 0 = unchecked) and `goal_time` (s) are
    the controller's `constraints` (xarm6_controllers.yaml: trajectory 1.0, goal 0.01, goal_time
    0.5): beyond the path tolerance while moving, or outside the goal tolerance goal_time after
    the end, the controller holds the current position ("Holding position due to state tolerance
    violation" / "Exceeded goal_time_tolerance: holding position...").
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        initial_positions: Sequence[float],
        position_limits: Optional[tuple[Sequence[float], Sequence[float]]] = None,
        path_tolerance: float = 0.0,
        goal_tolerance: float = 0.0,
        goal_time: float = 0.0,
    ) -> None:
        self.joint_names = list(joint_names)
        self._hold = np.asarray(initial_positions, float).copy()
        self._points: list[TrajectoryPoint] = []
        self._start = 0.0
        self._mode = 'linear'
        self._limits = (
            None
            if position_limits is None
            else (np.asarray(position_limits[0], float), np.asarray(position_limits[1], float))
        )
        self.path_tolerance = path_tolerance
        self.goal_tolerance = goal_tolerance
        self.goal_time = goal_time

    @property
    def active(self) -> bool:
        """True while a trajectory is set (it keeps holding its last point after the end)."""
        return bool(self._points)

    def delay(self, seconds: float) -> None:
        """Start the active trajectory `seconds` later (controller clock, s).

        For a sim whose physics stood still that long while its clock went on (a starved
        process): the trajectory then goes on from the point it had reached, as if the whole
        world had paused, instead of its setpoint jumping ahead by the pause.
        """
        if self._points:
            self._start += float(seconds)

    def hold(self, positions: Sequence[float]) -> None:
        """Drop any trajectory and hold `positions` (rad)."""
        self._points = []
        self._hold = np.asarray(positions, float).copy()

    def validate(
        self,
        joint_names: Sequence[str],
        points: Sequence[TrajectoryPoint],
        start_time: float,
        now: float,
    ) -> None:
        """Raise TrajectoryRejected (with the controller's reason) if the message is refused."""
        names = list(joint_names)
        dof = len(self.joint_names)
        if len(names) != dof:
            raise TrajectoryRejected(
                "Joints on incoming trajectory don't match the controller "
                f'joints ({len(names)} names for {self.joint_names}).'
            )
        if not names:
            raise TrajectoryRejected('Empty joint names on incoming trajectory.')
        if not points:
            raise TrajectoryRejected('Empty trajectory received.')
        for name in names:
            if name not in self.joint_names:
                raise TrajectoryRejected(
                    f"Incoming joint {name} doesn't match the controller's "
                    f'joints {self.joint_names}.'
                )
        if len(set(names)) != dof:  # the controller does not check this; its sort would be wrong
            raise TrajectoryRejected(
                f'joint_names {names} name a joint twice (stricter than the controller)'
            )
        last_v = _values(points[-1].velocities)
        if last_v is not None:
            for name, v in zip(names, last_v):
                if abs(v) > _FLOAT_EPSILON:  # (NaN passes here, as in C++; refused below)
                    raise TrajectoryRejected(
                        f'Velocity of last trajectory point of joint {name} is not zero: {v:.15f}'
                    )
        if start_time != 0.0 and start_time + points[-1].time_from_start < now:
            raise TrajectoryRejected(
                f'Received trajectory with non-zero start time ({start_time:f}) that ends in the '
                f'past ({start_time + points[-1].time_from_start:f})'
            )
        for i, p in enumerate(points):
            if i > 0 and not p.time_from_start > points[i - 1].time_from_start:
                raise TrajectoryRejected(
                    f'Time between points {i - 1} and {i} is not strictly increasing, it is '
                    f'{points[i - 1].time_from_start:f} and {p.time_from_start:f} respectively'
                )
            for field, values, allow_empty in (
                ('positions', p.positions, False),
                ('velocities', p.velocities, True),
                ('accelerations', p.accelerations, True),
            ):
                n = 0 if values is None else len(values)
                if not (allow_empty and n == 0) and n != dof:
                    raise TrajectoryRejected(
                        f'Mismatch between joint_names size ({dof}) and '
                        f'{field} ({n}) at point #{i}.'
                    )
                if n and not np.all(np.isfinite(np.asarray(values, float))):
                    raise TrajectoryRejected(
                        f'point #{i}: non-finite {field} (stricter than the '
                        'controller: a NaN would reach the hardware)'
                    )
            if p.effort is not None and len(p.effort):
                raise TrajectoryRejected(
                    'Trajectories with effort fields are only supported for '
                    "controllers using the 'effort' command interface."
                )
            if self._limits is not None:
                q = np.asarray(p.positions, float)
                order = [self.joint_names.index(j) for j in names]
                lower, upper = self._limits[0][order], self._limits[1][order]
                bad = np.flatnonzero((q < lower - 1e-9) | (q > upper + 1e-9))
                if bad.size:
                    j = int(bad[0])
                    raise TrajectoryRejected(
                        f'point #{i}: {names[j]} = {q[j]:.4f} rad is beyond its limits '
                        f'[{lower[j]:.4f}, {upper[j]:.4f}] (the xArm faults on such a command)'
                    )
        if not np.isfinite(start_time) or not np.isfinite(points[-1].time_from_start):
            raise TrajectoryRejected('non-finite stamp or time_from_start')

    def set_trajectory(
        self,
        joint_names: Sequence[str],
        points: Sequence[TrajectoryPoint],
        start_time: float,
        now: float,
        current_positions: Sequence[float],
        current_velocities: Optional[Sequence[float]] = None,
    ) -> None:
        """Replace the active trajectory; raise TrajectoryRejected (nothing changes) if refused.

        `start_time` 0 = now (controller clock, s). `current_*` is the measured state at `now`,
        the point before the trajectory.
        """
        self.validate(joint_names, points, start_time, now)
        names = list(joint_names)
        order = [names.index(j) for j in self.joint_names]
        has_vel = all(_values(p.velocities) is not None for p in points)
        has_acc = has_vel and all(_values(p.accelerations) is not None for p in points)
        mode = 'quintic' if has_acc else 'cubic' if has_vel else 'linear'
        reordered = [
            TrajectoryPoint(
                p.time_from_start,
                np.asarray(p.positions, float)[order],
                np.asarray(p.velocities, float)[order] if has_vel else None,
                np.asarray(p.accelerations, float)[order] if has_acc else None,
            )
            for p in points
        ]
        start = now if start_time == 0.0 else start_time
        current = np.asarray(current_positions, float)
        # The state at receipt is the point before the trajectory, at the time of receipt (also
        # for a future stamp: the controller moves towards the first point from receipt on).
        receipt = now - start
        if reordered[0].time_from_start > receipt:
            v0 = (
                np.zeros_like(current)
                if current_velocities is None
                else np.asarray(current_velocities, float)
            )
            reordered.insert(
                0,
                TrajectoryPoint(
                    receipt,
                    current,
                    v0 if has_vel else None,
                    np.zeros_like(current) if has_acc else None,
                ),
            )
        self._points, self._start, self._mode = reordered, start, mode

    @property
    def end_time(self) -> Optional[float]:
        """Controller-clock time of the last point (s), None without a trajectory."""
        return self._start + self._points[-1].time_from_start if self._points else None

    def check_tolerances(self, now: float, measured: Sequence[float]) -> Optional[str]:
        """Check path and goal tolerances at `now`; on a violation hold `measured` and say why."""
        if not self._points:
            return None
        measured = np.asarray(measured, float)
        desired = self.sample(now)[0]
        error = np.abs(desired - measured)
        end = self.end_time
        if now < end:
            if self.path_tolerance > 0 and np.any(error > self.path_tolerance):
                j = int(np.argmax(error))
                self.hold(measured)
                return (
                    f'Holding position due to state tolerance violation ({self.joint_names[j]}'
                    f' {error[j]:.3f} rad from the trajectory, tolerance '
                    f'{self.path_tolerance} rad)'
                )
        elif (
            self.goal_tolerance > 0
            and self.goal_time > 0
            and now > end + self.goal_time
            and np.any(error > self.goal_tolerance)
        ):
            self.hold(measured)
            return 'Exceeded goal_time_tolerance: holding position...'
        return None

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
            return _hermite_quintic(
                a.positions,
                a.velocities,
                a.accelerations,
                b.positions,
                b.velocities,
                b.accelerations,
                T,
                s,
            )
        if self._mode == 'cubic':
            return _hermite_cubic(a.positions, a.velocities, b.positions, b.velocities, T, s)
        frac = s / T
        return a.positions + frac * (b.positions - a.positions), (b.positions - a.positions) / T
