"""Servo mode: follow a streamed link_tcp target with IK per sample and Ruckig online (no ROS).

Each target (link_tcp in link_base, 4x4, metres) is solved by IK warm-started from the last
commanded joints; Ruckig then plans from the commanded state (position, velocity, acceleration
at this instant, so motion stays continuous) to rest at the new joints under the velocity,
acceleration and jerk limits, and the whole plan (at most `horizon` seconds) is sampled into
trajectory points that replace the previous ones. Each message therefore ends at rest: if the
stream stops, the arm settles at the last target instead of stopping abruptly. When the stream
goes stale, `brake` plans to rest as fast as the limits allow from the commanded state. Units:
radians, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from .kinematics import ArmKinematics
from .trajectory_planning import JointLimits, SampledTrajectory


class ServoRejected(ValueError):
    """A servo target that must not be followed; the message says why."""


@dataclass
class _Commanded:
    trajectory: Trajectory | None
    start: float  # time the trajectory began (caller's clock, s)
    hold: np.ndarray  # where the arm rests when no trajectory is active


class ServoController:
    """Turns a stream of TCP targets into short, limit-respecting joint trajectories."""

    def __init__(
        self,
        kinematics: ArmKinematics,
        limits: JointLimits,
        *,
        horizon: float = 2.0,
        dt: float = 0.01,
        max_joint_jump: float = 0.5,
        position_tolerance: float = 1e-3,
        rotation_tolerance: float = 0.01,
    ) -> None:
        self.kinematics = kinematics
        self.limits = limits
        self.dof = kinematics.dof
        self.horizon = horizon
        self.dt = dt
        self.max_joint_jump = max_joint_jump
        self.position_tolerance = position_tolerance
        self.rotation_tolerance = rotation_tolerance
        self._otg = Ruckig(self.dof)
        self._cmd: _Commanded | None = None

    def reset(self, q_measured: np.ndarray) -> None:
        """Start from the measured joints (rad), at rest: call when servoing (re)starts."""
        self._cmd = _Commanded(None, 0.0, np.asarray(q_measured, float).copy())

    @property
    def started(self) -> bool:
        """True after reset()."""
        return self._cmd is not None

    def commanded_state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) the arm is being commanded at time `now`."""
        cmd = self._require()
        if cmd.trajectory is None:
            zero = np.zeros(self.dof)
            return cmd.hold.copy(), zero, zero.copy()
        t = min(max(now - cmd.start, 0.0), cmd.trajectory.duration)
        p, v, a = cmd.trajectory.at_time(t)
        return np.asarray(p), np.asarray(v), np.asarray(a)

    def _require(self) -> _Commanded:
        if self._cmd is None:
            raise RuntimeError('ServoController.reset() must be called with the measured joints')
        return self._cmd

    def follow(self, target: np.ndarray, now: float) -> SampledTrajectory:
        """Plan towards TCP `target` (4x4, link_base) from the state commanded at `now`.

        Raises ServoRejected if IK fails or the answer jumps more than `max_joint_jump` rad
        from the commanded joints (a target that moved too far for one step).
        """
        p, v, a = self.commanded_state(now)
        result = self.kinematics.solve(
            target,
            p,
            restarts=0,
            position_tolerance=self.position_tolerance,
            rotation_tolerance=self.rotation_tolerance,
        )
        if not result.success:
            raise ServoRejected(
                f'target unreachable: IK residual {result.position_error * 1e3:.1f}'
                f' mm, {np.degrees(result.rotation_error):.2f} deg'
            )
        jump = float(np.max(np.abs(result.q - p)))
        if jump > self.max_joint_jump:
            raise ServoRejected(
                f'target needs a {jump:.2f} rad joint jump (limit {self.max_joint_jump} rad)'
            )
        return self._plan(p, v, a, result.q, now, ControlInterface.Position)

    def brake(self, now: float) -> SampledTrajectory:
        """Plan to rest from the state commanded at `now`, as fast as the limits allow."""
        p, v, a = self.commanded_state(now)
        return self._plan(p, v, a, None, now, ControlInterface.Velocity)

    def _plan(self, p, v, a, goal, now, interface) -> SampledTrajectory:
        inp = InputParameter(self.dof)
        inp.control_interface = interface
        inp.current_position, inp.current_velocity, inp.current_acceleration = (
            p.tolist(),
            v.tolist(),
            a.tolist(),
        )
        if goal is not None:
            inp.target_position = np.asarray(goal).tolist()
        inp.target_velocity = [0.0] * self.dof
        inp.target_acceleration = [0.0] * self.dof
        inp.max_velocity = self.limits.max_velocity
        inp.max_acceleration = self.limits.max_acceleration
        inp.max_jerk = self.limits.max_jerk
        trajectory = Trajectory(self.dof)
        result = self._otg.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise ServoRejected(f'Ruckig could not plan the servo step: {result}')
        self._cmd = _Commanded(trajectory, now, np.asarray(p, float))
        end = min(self.horizon, trajectory.duration)
        times = list(np.arange(0.0, end, self.dt)) + [end]
        if len(times) > 1 and times[-1] - times[-2] < 1e-6:
            times.pop()
        states = [trajectory.at_time(float(t)) for t in times]
        if trajectory.duration <= self.horizon:
            # Reached within the horizon: remember where it rests.
            self._cmd.hold = np.asarray(states[-1][0], float)
        return SampledTrajectory(
            np.asarray(times),
            np.array([s[0] for s in states]),
            np.array([s[1] for s in states]),
            np.array([s[2] for s in states]),
        )
