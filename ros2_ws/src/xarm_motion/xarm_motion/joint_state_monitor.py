"""The robot's measured arm state from /joint_states, trusted when consistent and fresh (no ROS).

/joint_states is an open topic: any process may publish on it. A motion planned from a wrong
start state makes the controller snap the arm to it, so every sample is checked before it is
believed:
- refused outright: an arm joint's position or velocity that is NaN or infinite, or name /
  position / velocity lengths that differ. Other joints' non-finite values are skipped, not
  refused: on the real xArm, /joint_states is joint_state_publisher's merge of xarm_api's
  <hw_ns>/joint_states, whose six gripper joints always carry NaN velocity and effort
  (xarm_driver.cpp, _init_xarm_gripper), so refusing them would refuse every sample;
- refused as implausible: an arm joint that moved further since the last accepted sample than
  the joint velocity limit allows (`jump_margin` x max_velocity x dt + `jump_slack`), e.g. a
  second publisher reporting another state, or a glitch. dt is the difference of the samples'
  header stamps (the driver's measurement times), never more than the receive-time difference
  + `burst_allowance` (0.2 s: a starved subscriber gets the newest of a queue at once, with
  gaps of several samples), so a late burst is judged right and a forged stamp widens the
  bound by 0.2 s at most (its next true sample then jumps back and is refused in turn);
- a new, self-consistent state that persists for `reanchor_samples` samples and
  `reanchor_time` with no sample agreeing with the old one in between (the arm really was
  moved, e.g. a simulator reset) is accepted. The refusals before it still block motion for
  `max_age`: if the old state was a second publisher that only paused (a starved process),
  its next samples are refused in turn and keep blocking, so motion never starts from the
  wrong one of two disagreeing states.
The state is usable (`state()`) only when every arm joint has been received, the last accepted
sample is younger than `max_age`, and no sample was refused as implausible within `max_age`:
two publishers that disagree block motion until one of them stops.
Units: radians, rad/s, seconds (any one clock, the caller's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np


class JointStateUnavailable(RuntimeError):
    """No consistent, fresh arm state: the message says why (no motion may start)."""


@dataclass
class JointStateCounts:
    """What the monitor did with the samples it saw."""

    accepted: int = 0
    non_finite: int = 0
    malformed: int = 0
    implausible: int = 0
    reanchored: int = 0
    last_refusal: str = ''

    def seen(self) -> int:
        """Return how many samples arrived at all, accepted or refused."""
        return self.accepted + self.non_finite + self.malformed + self.implausible


@dataclass
class _Candidate:
    positions: np.ndarray
    since: float
    last: float
    count: int = 1


@dataclass
class JointStateMonitor:
    """Merges /joint_states samples into one trusted arm state.

    `arm_joints`: the joint names planned for, base outwards; `max_velocity`: the fastest the
    joints can really move (rad/s, the hardware limit, not the planning limit), per joint or one
    for all, used for the plausibility bound.
    """

    arm_joints: Sequence[str]
    max_velocity: Sequence[float]
    max_age: float = 0.5
    jump_margin: float = 1.5
    jump_slack: float = 0.02
    burst_allowance: float = 0.2
    reanchor_time: float = 0.05
    reanchor_samples: int = 5
    counts: JointStateCounts = field(default_factory=JointStateCounts)

    def __post_init__(self) -> None:
        self.arm_joints = list(self.arm_joints)
        self._index = {j: i for i, j in enumerate(self.arm_joints)}
        self._vmax = np.broadcast_to(
            np.asarray(self.max_velocity, float), (len(self.arm_joints),)
        ).copy()
        self._q = np.full(len(self.arm_joints), np.nan)
        self._v = np.zeros(len(self.arm_joints))
        self._seen = np.zeros(len(self.arm_joints), bool)
        self._last_stamp: Optional[float] = None
        self._last_receive: Optional[float] = None
        self._last_refused: Optional[float] = None
        self._candidate: Optional[_Candidate] = None
        #: the other joints' latest finite positions (drive_joint, ...), by name
        self.other: dict[str, float] = {}
        #: when each of them was received (s, the caller's clock)
        self.other_time: dict[str, float] = {}

    def update(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float],
        receive_time: float,
        stamp_time: Optional[float] = None,
    ) -> Optional[str]:
        """Take one /joint_states sample; return None if accepted, else why it was refused.

        `receive_time`: when it arrived (s, the node clock); `stamp_time`: its header.stamp (s,
        the same clock), None if not set.
        """
        reason = self._check(names, positions, velocities)
        if reason:
            self.counts.last_refusal = reason
            return reason
        values = dict(zip(names, positions))
        speeds = dict(zip(names, velocities)) if len(velocities) else {}
        for name, value in values.items():
            if name not in self._index and np.isfinite(value):
                self.other[name] = float(value)
                self.other_time[name] = receive_time
        arm = [j for j in names if j in self._index]
        if not arm:
            return None
        idx = np.array([self._index[j] for j in arm])
        q = np.array([values[j] for j in arm], float)
        known = self._seen[idx]
        if np.any(known) and self._last_receive is not None:
            dt = max(receive_time - self._last_receive, 0.0)
            if stamp_time is not None and self._last_stamp is not None:
                dt = min(max(stamp_time - self._last_stamp, 0.0), dt + self.burst_allowance)
            bound = self.jump_margin * self._vmax[idx] * dt + self.jump_slack
            step = np.abs(q - self._q[idx])
            bad = known & (step > bound)
            if np.any(bad):
                j = int(np.flatnonzero(bad)[0])
                reason = (
                    f'{arm[j]} moved {step[j]:.3f} rad in {dt * 1000:.0f} ms (at most '
                    f'{bound[j]:.3f} rad at {self._vmax[idx][j]:.2f} rad/s): two publishers '
                    'disagree or the state jumped'
                )
                if self._track_candidate(idx, q, receive_time):
                    reason = None
                    self.counts.reanchored += 1
                    self.counts.last_refusal = (
                        f'state jumped and stayed ({arm[j]} by {step[j]:.3f} rad): re-anchored'
                    )
                else:
                    self.counts.implausible += 1
                    self.counts.last_refusal = reason
                    self._last_refused = receive_time
                    return reason
        self._candidate = None
        self._q[idx] = q
        self._v[idx] = [speeds.get(j, 0.0) for j in arm]
        self._seen[idx] = True
        self._last_receive = receive_time
        self._last_stamp = stamp_time
        self.counts.accepted += 1
        return None

    def _check(self, names, positions, velocities) -> Optional[str]:
        if len(names) != len(positions):
            self.counts.malformed += 1
            return f'{len(names)} names but {len(positions)} positions'
        if len(velocities) and len(velocities) != len(names):
            self.counts.malformed += 1
            return f'{len(names)} names but {len(velocities)} velocities'
        if len(set(names)) != len(names):
            self.counts.malformed += 1
            return 'a joint is named twice'
        for kind, values in (('position', positions), ('velocity', velocities)):
            bad = [
                n
                for n, v in zip(names, np.asarray(values, float))
                if n in self._index and not np.isfinite(v)
            ]
            if bad:
                self.counts.non_finite += 1
                return f'non-finite {kind} of {bad[0]}'
        return None

    def _track_candidate(self, idx: np.ndarray, q: np.ndarray, now: float) -> bool:
        """Return True when the refused state has persisted self-consistently.

        That is reanchor_samples samples over reanchor_time, with no accepted sample since it began.
        """
        c = self._candidate
        if c is not None and c.positions.shape == q.shape:
            dt = max(now - c.last, 0.0)
            if np.all(
                np.abs(q - c.positions) <= self.jump_margin * self._vmax[idx] * dt + self.jump_slack
            ):
                c.positions, c.last, c.count = q, now, c.count + 1
                # (An accepted sample drops the candidate, so all of these came in a row; the
                # receive times alone cannot tell, as a sim clock can stand still between them.)
                return c.count >= self.reanchor_samples and now - c.since >= self.reanchor_time
        self._candidate = _Candidate(q, now, now)
        return False

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """(positions rad, velocities rad/s) of the arm joints; raise JointStateUnavailable."""
        missing = [j for j, seen in zip(self.arm_joints, self._seen) if not seen]
        if self._last_receive is None:
            raise JointStateUnavailable('no /joint_states yet')
        if missing:
            raise JointStateUnavailable(f'/joint_states lacks {missing}')
        age = now - self._last_receive
        if age > self.max_age:
            raise JointStateUnavailable(
                f'/joint_states is {age:.2f} s old (limit {self.max_age} s)'
            )
        if self._last_refused is not None and now - self._last_refused <= self.max_age:
            raise JointStateUnavailable(
                f'/joint_states inconsistent: {self.counts.last_refusal} '
                f'({now - self._last_refused:.2f} s ago; no motion until {self.max_age} s '
                'without one)'
            )
        return self._q.copy(), self._v.copy()

    def other_position(self, name: str, now: float) -> Optional[float]:
        """Return a non-arm joint's last position (rad), None unless received within max_age."""
        t = self.other_time.get(name)
        return None if t is None or now - t > self.max_age else self.other[name]

    def predicted(self, now: float, horizon: float = 0.1) -> np.ndarray:
        """Return where the arm joints are at `now` (rad), from the last accepted sample.

        That sample moved on by its velocities for its age (from its stamp, else its arrival; at
        most `horizon` s). The estop's hold point: a sample is one /joint_states period plus
        delivery old, and a hold behind a moving arm makes it spring back. Raise
        JointStateUnavailable as `state` does.
        """
        q, v = self.state(now)
        since = self._last_stamp if self._last_stamp is not None else self._last_receive
        return q + v * float(np.clip(now - since, 0.0, horizon))

    def latest(self) -> np.ndarray:
        """Return the last accepted positions (rad; NaN for joints never received), unchecked."""
        return self._q.copy()
