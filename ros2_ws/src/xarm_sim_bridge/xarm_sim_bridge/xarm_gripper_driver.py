"""What xarm_api's gripper action does with a goal, as a clocked model (no ROS, no pybullet).

Read from xarm_ros2 (jazzy) xarm_api/src/xarm_driver.cpp, `_xarm_gripper_action_execute`, and
xarm_api/config/xarm_params.yaml (`xarm_gripper`: max_pos 850, frequency 10, threshold 3,
threshold_times 10):
- Goal `command.position` is in drive_joint units (0 = open, 0.85 = closed); the driver sends
  |max_pos - 1000 * position| pulses (850 = open) to the gripper. Every goal is accepted;
  max_effort is logged and ignored. A cancel request is accepted and ignored: the motion goes on.
- It polls the gripper position at `frequency` Hz, publishing each reading as feedback (and on
  the driver's joint states). The goal SUCCEEDS when the position has changed by less than
  `threshold` pulses for `threshold_times` polls in a row and is within 15 pulses of the target,
  or else when the SDK's blocking move returns (the gripper stopped, e.g. on an object it
  holds; or the SDK's 10 s timeout). The SDK's stop criterion is not in xarm_ros2: modelled as
  `sdk_still_polls` polls without a change of `threshold` pulses.
- The result carries `position` only (the final reading, drive_joint units); xarm_api never sets
  `stalled`, `reached_goal` or `effort`. A grasp shows as a final position short of the target.
Units: drive_joint radians (0..0.85), pulses (0..850), seconds of the caller's clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

SDK_TIMEOUT = 10.0  # s, the SDK's default wait timeout (the driver passes timeout -1)


@dataclass
class GripperDriverConfig:
    """xarm_params.yaml `xarm_gripper` values (pulses, Hz, counts)."""

    max_pos: float = 850.0
    frequency: float = 10.0
    threshold: float = 3.0
    threshold_times: int = 10
    sdk_still_polls: int = 10


def to_pulses(position: float, config: GripperDriverConfig = GripperDriverConfig()) -> float:
    """drive_joint position (rad) -> gripper pulses, as the driver converts a goal."""
    return abs(config.max_pos - position * 1000.0)


def to_position(pulses: float, config: GripperDriverConfig = GripperDriverConfig()) -> float:
    """Convert gripper pulses to the drive_joint position (rad), as the driver reports readings."""
    return abs(config.max_pos - pulses) / 1000.0


@dataclass
class GripperGoal:
    """One accepted goal's progress through the driver's polling loop."""

    target_pulses: float
    started: float
    next_poll: float
    last_pulses: float
    still: int = 0
    sdk_still: int = 0
    result: Optional[float] = None  # final position (rad) once done
    feedback: list = field(default_factory=list)  # positions (rad) read since last taken

    @property
    def done(self) -> bool:
        """True once the goal has its result."""
        return self.result is not None


class XArmGripperDriverModel:
    """Clocked model of the driver's goal handling.

    Start goals, poll them with the gripper's measured drive_joint position, read feedback and
    results.
    """

    def __init__(self, config: GripperDriverConfig = GripperDriverConfig()) -> None:
        self.config = config
        self.goals: list[GripperGoal] = []

    def start(self, position: float, now: float) -> tuple[GripperGoal, float]:
        """Accept a goal (drive_joint rad); return it and the drive target the gripper now moves to.

        The target is in rad, the pulses clipped to the gripper's range.
        """
        pulses = to_pulses(position, self.config)
        goal = GripperGoal(
            pulses, now, now + 1.0 / self.config.frequency, last_pulses=-self.config.max_pos
        )
        self.goals.append(goal)
        drive = to_position(min(max(pulses, 0.0), self.config.max_pos), self.config)
        return goal, drive

    def delay(self, seconds: float) -> None:
        """Move every running goal's clock `seconds` later (s; see JointTrajectoryFollower.delay).

        Otherwise the polls of a pause would all run at once on one unchanged reading, count
        the gripper as stopped and end a goal whose gripper had not moved yet.
        """
        for goal in self.goals:
            if not goal.done:
                goal.started += seconds
                goal.next_poll += seconds

    def poll(self, now: float, drive_position: float) -> None:
        """Advance every running goal to `now` with the gripper at `drive_position` (rad)."""
        c = self.config
        pulses = to_pulses(drive_position, c)
        for goal in self.goals:
            while not goal.done and now >= goal.next_poll:
                goal.next_poll += 1.0 / c.frequency
                goal.feedback.append(to_position(pulses, c))
                change = abs(goal.last_pulses - pulses)
                if change < c.threshold:
                    goal.still += 1
                    goal.sdk_still += 1
                    if goal.still >= c.threshold_times and abs(goal.target_pulses - pulses) < 15:
                        goal.result = to_position(pulses, c)
                else:
                    goal.still = 0
                    goal.sdk_still = 0
                    goal.last_pulses = pulses
                # The SDK's blocking move returns when the gripper stopped (or on its timeout):
                # the loop ends and the goal succeeds with the last reading.
                if not goal.done and (
                    goal.sdk_still >= c.sdk_still_polls or now - goal.started >= SDK_TIMEOUT
                ):
                    goal.result = to_position(pulses, c)

    def take_feedback(self, goal: GripperGoal) -> list[float]:
        """Take the readings (rad) of `goal` since the last call; a finished goal is forgotten."""
        readings, goal.feedback = goal.feedback, []
        if goal.done and goal in self.goals:
            self.goals.remove(goal)
        return readings
