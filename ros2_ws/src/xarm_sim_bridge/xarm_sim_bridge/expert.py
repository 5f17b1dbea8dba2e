"""Run a task's scripted expert in-process (no ROS): the fast evaluator of the task suite.

Each expert keyframe goes through the same code as on the ROS graph: xarm_motion's
make_keyframe checks and KeyframePlanner (IK + Ruckig) plan it, the sim's
JointTrajectoryFollower executes the joint trajectory at the control period, stepping physics,
and the keyframe ends like in `trajectory`: arrival within `arrival_tolerance` (else ABORTED
after `settle_timeout`), then a gripper goal to the sim's model of xarm_api's gripper action
(xarm_gripper_driver) whose result is judged by xarm_motion's gripper_outcome. Frames:
link_base, metres, radians.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from .joint_trajectory_follower import JointTrajectoryFollower, TrajectoryPoint
from .sim_world import ARM_JOINTS, SimWorld
from .tasks import ExpertKeyframe, TaskEpisode, start_episode
from .xarm_gripper_driver import XArmGripperDriverModel

# The `trajectory` node's defaults (xarm_motion/config/trajectory.yaml); pass that file's
# parameters to InProcessExecutor to follow a changed configuration.
MOTION_DEFAULTS: dict = {
    'max_velocity': 2.14,
    'max_acceleration': 10.0,
    'max_jerk': 50.0,
    'workspace_min': [0.05, -0.6, -0.02],
    'workspace_max': [0.9, 0.6, 0.8],
    'approach_distance': 0.10,
    'approach_steps': 3,
    'ik_position_tolerance': 0.001,
    'ik_rotation_tolerance': 0.01,
    'arrival_tolerance': 0.01,
    'settle_timeout': 2.0,
    'gripper_timeout': 15.0,
    'sample_period': 0.01,
}


def load_motion_parameters(path) -> dict:
    """Return the `/**: ros__parameters` of a trajectory.yaml merged over MOTION_DEFAULTS."""
    import yaml

    with open(path) as f:
        doc = yaml.safe_load(f) or {}
    params = dict(MOTION_DEFAULTS)
    for section in doc.values():
        params.update((section or {}).get('ros__parameters', {}))
    return params


@dataclass
class KeyframeOutcome:
    """How one keyframe ended: 'SUCCEEDED' or 'ABORTED' with the reason, and its sim time (s)."""

    status: str
    reason: str = ''
    duration: float = 0.0


@dataclass
class EpisodeResult:
    """One expert episode: success, per-keyframe outcomes, sim seconds and wall seconds."""

    task: str
    variation: int
    seed: int
    success: bool
    outcomes: list[KeyframeOutcome] = field(default_factory=list)
    sim_time: float = 0.0
    wall_time: float = 0.0


class InProcessExecutor:
    """Executes keyframes on a SimWorld the way `trajectory` + `sim` do, 100 Hz control ticks."""

    def __init__(
        self, world: SimWorld, parameters: Mapping | None = None, control_period: float = 0.01
    ) -> None:
        from xarm_motion.keyframe_execution import KeyframePlanner, Workspace
        from xarm_motion.kinematics import ArmKinematics
        from xarm_motion.trajectory_planning import JointLimits, JointMotionPlanner

        p = dict(MOTION_DEFAULTS, **(parameters or {}))
        self.params = p
        self.world = world
        kinematics = ArmKinematics(p.get('urdf_path') or None)
        limits = JointLimits.uniform(
            kinematics.dof, p['max_velocity'], p['max_acceleration'], p['max_jerk']
        )
        self.planner = KeyframePlanner(
            kinematics,
            JointMotionPlanner(limits),
            approach_distance=p['approach_distance'],
            approach_steps=p['approach_steps'],
            position_tolerance=p['ik_position_tolerance'],
            rotation_tolerance=p['ik_rotation_tolerance'],
            dt=p['sample_period'],
        )
        self.workspace = Workspace(
            np.asarray(p['workspace_min'], float), np.asarray(p['workspace_max'], float)
        )
        self.control_period = control_period
        self.substeps = max(1, int(round(control_period / world.config.physics_timestep)))
        _, q, _ = world.joint_state()
        self.arm = JointTrajectoryFollower(ARM_JOINTS, q[:6])
        self.gripper = XArmGripperDriverModel()
        self.gripper_target: float | None = None  # as `trajectory`: not sent again when equal
        self.time = 0.0
        self.on_tick: Callable[[SimWorld], None] | None = None

    def reset(self, on_tick: Callable[[SimWorld], None] | None = None) -> None:
        """Hold the world's current joints (call after world.reset()); set the tick callback."""
        self.on_tick = on_tick
        _, q, _ = self.world.joint_state()
        self.arm.hold(q[:6])
        self.gripper_target = None

    def tick(self) -> None:
        """Run one control period.

        Sample the arm follower, step physics, poll the gripper driver, call on_tick.
        """
        arm_q, arm_v = self.arm.sample(self.time)
        self.world.set_arm_targets(arm_q, arm_v)
        self.world.step(self.substeps)
        self.time += self.control_period
        self.gripper.poll(self.time, float(self.world.joint_state()[1][6]))
        if self.on_tick is not None:
            self.on_tick(self.world)

    def run_for(self, seconds: float) -> None:
        """Tick for `seconds` of sim time."""
        for _ in range(int(round(seconds / self.control_period))):
            self.tick()

    def execute(self, kf: ExpertKeyframe) -> KeyframeOutcome:
        """Plan and run one keyframe to its end (arm, arrival check, gripper)."""
        from xarm_motion.keyframe_execution import KeyframeRejected, gripper_outcome, make_keyframe

        start = self.time
        _, q, v = self.world.joint_state()
        try:
            keyframe = make_keyframe(
                'link_base',
                kf.position,
                kf.quaternion,
                ['gripper_open', 'ignore_collisions'],
                [float(kf.gripper_open), float(kf.ignore_collisions)],
                self.workspace,
            )
            plan = self.planner.plan(keyframe, q[:6])
        except (KeyframeRejected, ValueError) as exc:
            return KeyframeOutcome('ABORTED', f'refused: {exc}')
        traj = plan.trajectory
        points = [
            TrajectoryPoint(float(t), p, vel, acc)
            for t, p, vel, acc in zip(
                traj.times, traj.positions, traj.velocities, traj.accelerations
            )
        ]
        self.arm.set_trajectory(ARM_JOINTS, points, self.time, self.time, q[:6], v[:6])
        self.run_for(traj.duration)
        deadline = self.time + self.params['settle_timeout']
        while True:
            error = float(np.max(np.abs(self.world.joint_state()[1][:6] - plan.goal)))
            if error <= self.params['arrival_tolerance']:
                break
            if self.time > deadline:
                return KeyframeOutcome(
                    'ABORTED',
                    f'arm did not reach the goal: joint error {error:.3f} rad',
                    self.time - start,
                )
            self.tick()
        target = plan.gripper_position
        if self.gripper_target == target:
            return KeyframeOutcome('SUCCEEDED', '', self.time - start)
        self.gripper_target = None
        goal, drive = self.gripper.start(target, self.time)
        self.world.set_gripper_target(drive)
        deadline = self.time + self.params['gripper_timeout']
        while not goal.done:
            if self.time > deadline:
                return KeyframeOutcome('ABORTED', 'the gripper gave no result', self.time - start)
            self.tick()
        self.gripper.take_feedback(goal)
        ok, what = gripper_outcome(target, goal.result)
        if ok:
            self.gripper_target = target
        return KeyframeOutcome('SUCCEEDED' if ok else 'ABORTED', what, self.time - start)


def run_expert_episode(
    world: SimWorld,
    executor: InProcessExecutor,
    task: str,
    variation: int,
    seed: int,
    stop_on_abort: bool = True,
) -> EpisodeResult:
    """Start (task, variation, seed) in `world`, run its expert through `executor`, judge it."""
    wall = time.perf_counter()
    episode: TaskEpisode = start_episode(world, task, variation, seed)
    executor.reset(on_tick=episode.update)
    t0 = executor.time
    result = EpisodeResult(task, variation, seed, False)
    for kf in episode.expert_keyframes(world):
        outcome = executor.execute(kf)
        result.outcomes.append(outcome)
        if outcome.status != 'SUCCEEDED' and stop_on_abort:
            break
    executor.run_for(0.3)  # let released objects come to rest before judging
    result.success = bool(episode.success(world))
    result.sim_time = executor.time - t0
    result.wall_time = time.perf_counter() - wall
    return result
