"""`trajectory`: keyframe pose -> Pinocchio IK -> Ruckig joint trajectory -> the xArm controller.

Thin ROS layer over xarm_motion.keyframe_execution; the rules are in docs/interfaces.md.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
import uuid
from dataclasses import dataclass

import numpy as np
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from gnfactor_common.contract import (
    ESTOP,
    GRIPPER_JOINT,
    JOINT_STATES,
    KEYFRAME_GRIPPER,
    KEYFRAME_POSE,
    KEYFRAME_STATUS,
    PLANNED_PATH,
)
from gnfactor_common.dedicated_executor import DedicatedExecutorNode
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import LATCHED, reliable
from gnfactor_common.stamps import stamp_seconds

from .joint_state_monitor import JointStateMonitor, JointStateUnavailable
from .keyframe_execution import (
    ArmPlan,
    Keyframe,
    KeyframePlanner,
    KeyframeRejected,
    StampPairer,
    StatusMemory,
    check_tcp_path,
    gripper_outcome,
    make_keyframe,
    tcp_path,
)
from .ros_common import (
    GripperActionClient,
    declare_robot,
    hold_message,
    joint_trajectory_message,
    planned_path_markers,
)
from .trajectory_planning import JointMotionPlanner

#: `trajectory`'s own parameters (config/trajectory.yaml's `trajectory` section), besides
#: ros_common.ROBOT_PARAMETERS. All read at start-up only.
TRAJECTORY_PARAMETERS = {
    'approach_distance': (0.10, 'pre-pose back-off along tool z when ignore_collisions is 0, m'),
    'approach_steps': (
        3,
        'IK-solved rest-to-rest steps of the straight-in approach (1 step: up '
        'to ~5 mm off the line)',
    ),
    'pair_timeout': (0.5, 'a lone pose or gripper half is dropped, s'),
    'max_joint_state_age': (0.5, 'refuse keyframes on older state, s'),
    'state_wait': (
        1.0,
        'a keyframe waits this long for a fresh, consistent /joint_states before it is refused, s',
    ),
    'first_state_wait': (
        10.0,
        'the same wait before the first /joint_states sample ever arrived (start-up: DDS '
        'discovery of the driver can take seconds on a loaded machine), s',
    ),
    'ik_position_tolerance': (0.001, 'IK residual accepted, m'),
    'ik_rotation_tolerance': (0.01, 'IK residual accepted, rad'),
    'arrival_tolerance': (0.01, 'joint error counted as arrived, rad'),
    'settle_timeout': (2.0, 'time allowed to arrive after the motion, s'),
    'sample_period': (0.01, 'trajectory point spacing, s'),
    'min_tcp_height': (
        -0.02,
        'table plane: the TCP never goes below this z anywhere along a motion, m, link_base',
    ),
    'dry_run': (
        False,
        'plan every keyframe and publish its path on '
        '/gnfactor/motion/planned_path, but never move (status ABORTED "dry run")',
    ),
    'confirm': (
        False,
        'each keyframe waits, planned and shown, for ~/confirm (std_srvs/Trigger) '
        'or Enter in the terminal before it moves',
    ),
    'confirm_timeout': (120.0, 'a keyframe not confirmed this long is ABORTED, s'),
    'debug_planning_delay': (0.0, 'TEST ONLY: s added to every plan, to estop during one'),
}


@dataclass
class _Execution:
    stamp: Time
    goal_id: bytes
    plan: ArmPlan
    phase: str  # ('confirm' ->) 'arm' -> 'settle' -> 'gripper'
    phase_end: float  # node-clock seconds when the phase's motion time is over
    settle_deadline: float = 0.0  # the phase's deadline (s): confirmation, arrival, gripper result
    gripper_sent: bool = False  # False: the gripper is at the target already
    gripper_start: float | None = None  # drive_joint (rad) when the gripper goal went out


class TrajectoryNode(Node):
    """Executes keyframes on the arm and the gripper; reports each one on the status topic."""

    def __init__(self) -> None:
        super().__init__('trajectory')
        # Hand the GIL over every 1 ms (Python's default: 5 ms): the estop thread then waits at
        # most that for a busy planning or joint-state thread of this process.
        sys.setswitchinterval(0.001)
        robot = declare_robot(self)
        p = declare_parameters(self, TRAJECTORY_PARAMETERS)
        self.pair_timeout = p['pair_timeout']
        self.max_state_age = p['max_joint_state_age']
        self.state_wait = p['state_wait']
        self.first_state_wait = max(p['first_state_wait'], self.state_wait)
        self.arrival_tolerance = p['arrival_tolerance']
        self.settle_timeout = p['settle_timeout']
        self.debug_planning_delay = p['debug_planning_delay']
        self.min_tcp_height = p['min_tcp_height']
        self.dry_run = p['dry_run']
        self.confirm = p['confirm']
        self.confirm_timeout = p['confirm_timeout']

        self.planner = KeyframePlanner(
            robot.kinematics,
            JointMotionPlanner(robot.limits),
            approach_distance=p['approach_distance'],
            approach_steps=p['approach_steps'],
            position_tolerance=p['ik_position_tolerance'],
            rotation_tolerance=p['ik_rotation_tolerance'],
            dt=p['sample_period'],
        )
        self.workspace = robot.workspace
        self.gripper_timeout = robot.gripper_timeout
        # (target, final position) of the last gripper goal that succeeded. A keyframe with the
        # same target is not sent again (the driver takes ~1 s to answer) while a fresh
        # drive_joint reading shows the gripper still there; anything else (no reading, as on
        # the ros2_control robot, or a gripper opened by a reset) sends the goal.
        self.gripper_done: tuple[float, float] | None = None
        self.arm_joints = list(robot.kinematics.joint_names)
        self.pairer: StampPairer = StampPairer(self.pair_timeout)
        self.seen: StatusMemory = StatusMemory()
        self.joints = JointStateMonitor(
            self.arm_joints, robot.plausible_velocity, max_age=self.max_state_age
        )
        self.estop = False
        self.execution: _Execution | None = None
        # The estop runs on a node and thread of its own (below), so it is handled at once even
        # while a keyframe is being planned; this lock orders the two.
        self.lock = threading.RLock()

        self.arm_pub = self.create_publisher(JointTrajectory, robot.arm_topic, reliable())
        self.gripper = GripperActionClient(self, robot.gripper_action)
        self.status_pub = self.create_publisher(GoalStatus, KEYFRAME_STATUS, reliable())
        self.path_pub = self.create_publisher(MarkerArray, PLANNED_PATH, reliable())
        self.kinematics = robot.kinematics
        self._confirmed = threading.Event()
        if self.confirm:
            self.create_service(
                Trigger,
                '~/confirm',
                self._on_confirm,
                callback_group=MutuallyExclusiveCallbackGroup(),
            )
            if sys.stdin is not None and sys.stdin.isatty():
                threading.Thread(target=self._read_terminal, daemon=True).start()
        # The estop thread reads the joint state too: the monitor's updates take the lock.
        self.create_subscription(JointState, JOINT_STATES, self._on_joint_state, reliable())
        # Keyframes in their own group too: planning, and waiting for a consistent state, must
        # not block the default group, which carries the control tick and (use_sim_time) /clock.
        keyframes = MutuallyExclusiveCallbackGroup()
        self.create_subscription(
            PoseStamped, KEYFRAME_POSE, self._on_pose, reliable(), callback_group=keyframes
        )
        self.create_subscription(
            JointState, KEYFRAME_GRIPPER, self._on_gripper, reliable(), callback_group=keyframes
        )
        # The estop lives on a node of its own with its own single-threaded executor and
        # thread: it is handled at once whatever this node's executor is busy with (planning,
        # a burst of joint states), and its hold goes out on its own publisher.
        self.estop_listener = DedicatedExecutorNode('trajectory_estop', self.context, 'estop')
        self.estop_arm_pub = self.estop_listener.node.create_publisher(
            JointTrajectory, robot.arm_topic, reliable()
        )
        self.estop_listener.node.create_subscription(Bool, ESTOP, self._on_estop, LATCHED)
        self.estop_listener.start()
        self.create_timer(0.02, self._tick)
        lim = robot.limits
        self.get_logger().info(
            f'ready: {len(self.arm_joints)} joints -> {robot.arm_topic}, limits '
            f'{lim.max_velocity[0]} rad/s, {lim.max_acceleration[0]} rad/s^2, '
            f'{lim.max_jerk[0]} rad/s^3'
        )

    def destroy_node(self) -> None:
        """Stop the estop thread before the nodes go."""
        self.estop_listener.stop()
        super().destroy_node()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --- inputs ---------------------------------------------------------------------------
    def _on_joint_state(self, msg: JointState) -> None:
        with self.lock:
            refused = self.joints.update(
                msg.name, msg.position, msg.velocity, self._now(), stamp_seconds(msg.header.stamp)
            )
        if refused:
            c = self.joints.counts
            self.get_logger().error(
                f'/joint_states sample refused: {refused} (refused so far: {c.non_finite} '
                f'non-finite, {c.malformed} malformed, {c.implausible} implausible)',
                throttle_duration_sec=1.0,
            )

    def _repeated(self, key: tuple[int, int], stamp: Time) -> bool:
        """Answer a keyframe half already handled with its status; True if so (not run again)."""
        known = self.seen.get(key)
        if known is None:
            return False
        goal_id, status = known
        self._publish_status(stamp, goal_id, status)
        self.get_logger().info(
            f'keyframe {key[0]}.{key[1]:09d} received again: not executed '
            f'again, its status ({status}) sent again'
        )
        return True

    def _on_pose(self, msg: PoseStamped) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self._repeated(key, msg.header.stamp):
            return
        pair = self.pairer.add_pose(key, msg, self._now())
        if pair:
            self._execute(*pair)

    def _on_gripper(self, msg: JointState) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self.seen.get(key) is not None:  # the pose half answers a repeat
            return
        pair = self.pairer.add_gripper(key, msg, self._now())
        if pair:
            self._execute(*pair)

    def _on_estop(self, msg: Bool) -> None:
        # Runs in its own executor thread. The hold goes out first, without the lock: on a
        # loaded machine the thread holding it (a joint-state callback, the control tick) can
        # be descheduled for tens of milliseconds, and the stop must not wait for it.
        # (self.execution and the monitor are only read here; the plan sample is pure.)
        pressed = msg.data and not self.estop
        if pressed:
            self.estop = True  # every other path checks it before sending anything
            # A hold point where the arm is (an empty trajectory is dropped by the JTC).
            self.estop_arm_pub.publish(hold_message(self.arm_joints, self._hold_positions()))
        with self.lock:
            if pressed:
                # Again under the lock: a keyframe that passed its estop check just before the
                # flag was set has been sent by now (sending holds the lock), so the hold is the
                # last word. The JTC takes the newest trajectory, and a hold again is harmless.
                self.estop_arm_pub.publish(hold_message(self.arm_joints, self._hold_positions()))
                if self.execution and self.execution.phase == 'gripper':
                    self.gripper.cancel()  # accepted and ignored by xarm_api: it finishes
                    self.gripper_done = None
                if self.execution:
                    self._finish(GoalStatus.STATUS_ABORTED, 'estop pressed during the motion')
                self.get_logger().warn('ESTOP: arm held; keyframes refused until estop is false')
            elif not msg.data and self.estop:
                self.estop = False
                self.get_logger().info('estop released')

    def _wait_for_state(self) -> np.ndarray:
        """Return the trusted arm joints (rad), waiting up to `state_wait` for them.

        A keyframe that arrives with the first samples after a jump (a sim episode build teleports
        the arm) starts once the state is consistent again instead of being refused. Before the
        first sample ever arrived (start-up), it waits up to `first_state_wait`: nothing moves
        either way, but a graph started on a loaded machine does not refuse its first keyframe
        while DDS is still matching the driver's /joint_states (seen: 1.9 s).
        """
        with self.lock:
            started = self.joints.counts.seen() > 0
        wait = self.state_wait if started else self.first_state_wait
        deadline = time.monotonic() + wait
        while True:
            with self.lock:
                try:
                    return self.joints.state(self._now())[0]
                except JointStateUnavailable:
                    if time.monotonic() >= deadline or self.estop:
                        raise
            time.sleep(0.01)

    def _hold_positions(self) -> np.ndarray:
        """Return where to stop (rad): where the measured arm is now, else the last measured.

        The last /joint_states sample moved on by its velocities for its age, not the plan's
        position now: the arm lags the plan by the trajectory's delivery and its tracking error
        (hundreds of ms on a loaded machine), and a hold ahead of or behind the arm makes it jump.
        """
        try:
            return self.joints.predicted(self._now())
        except JointStateUnavailable as exc:
            self.get_logger().error(f'estop: {exc}; holding at the last measured position')
            return np.nan_to_num(self.joints.latest())

    # --- execution ------------------------------------------------------------------------
    def _current_arm_joints(self) -> np.ndarray:
        return self.joints.latest()

    def _execute(self, pose: PoseStamped, gripper: JointState) -> None:
        stamp = pose.header.stamp
        goal_id = uuid.uuid4().bytes
        try:
            if self.estop:
                raise KeyframeRejected('estop is active')
            start_joints = self._wait_for_state()
            o, q = pose.pose.position, pose.pose.orientation
            keyframe: Keyframe = make_keyframe(
                pose.header.frame_id,
                (o.x, o.y, o.z),
                (q.x, q.y, q.z, q.w),
                gripper.name,
                gripper.position,
                self.workspace,
            )
            plan = self.planner.plan(keyframe, start_joints)
            path = tcp_path(self.kinematics, plan.trajectory, stride=5)
            check_tcp_path(path, self.workspace, self.min_tcp_height)
            if self.debug_planning_delay:
                time.sleep(self.debug_planning_delay)
        except (KeyframeRejected, JointStateUnavailable, ValueError) as exc:
            self._publish_status(stamp, goal_id, GoalStatus.STATUS_ABORTED)
            self.get_logger().error(f'keyframe {stamp.sec}.{stamp.nanosec:09d} refused: {exc}')
            return
        except Exception as exc:  # noqa: BLE001 - a planner bug must not end the node
            self._publish_status(stamp, goal_id, GoalStatus.STATUS_ABORTED)
            self.get_logger().error(
                f'keyframe {stamp.sec}.{stamp.nanosec:09d} refused: '
                f'planning failed: {exc!r}\n{traceback.format_exc()}'
            )
            return
        self.path_pub.publish(planned_path_markers(path, stamp))
        with self.lock:  # an estop handled during the planning wins: nothing is sent
            if self.estop:
                self._publish_status(stamp, goal_id, GoalStatus.STATUS_ABORTED)
                self.get_logger().error(
                    f'keyframe {stamp.sec}.{stamp.nanosec:09d} refused: '
                    'estop pressed while it was being planned'
                )
                return
            if self.dry_run:
                self._publish_status(stamp, goal_id, GoalStatus.STATUS_ABORTED)
                self.get_logger().info(
                    f'keyframe {stamp.sec}.{stamp.nanosec:09d}: dry run: planned '
                    f'{plan.trajectory.duration:.2f} s (path on /gnfactor/motion/planned_path), '
                    'not sent'
                )
                return
            self._start(stamp, goal_id, plan)

    def _start(self, stamp: Time, goal_id: bytes, plan: ArmPlan) -> None:
        if self.execution:
            self._finish(GoalStatus.STATUS_ABORTED, 'replaced by a newer keyframe')
        now = self._now()
        self._publish_status(stamp, goal_id, GoalStatus.STATUS_EXECUTING)
        self.execution = _Execution(
            stamp, goal_id, plan, 'confirm', now, settle_deadline=now + self.confirm_timeout
        )
        if not self.confirm:
            self._send(self.execution, now)
            return
        self._confirmed.clear()
        self.get_logger().warn(
            f'keyframe {stamp.sec}.{stamp.nanosec:09d} planned ({plan.trajectory.duration:.2f} s, '
            f'gripper -> {plan.gripper_position:.2f}): waiting for confirmation: Enter here or '
            f'`ros2 service call {self.get_fully_qualified_name()}/confirm std_srvs/srv/Trigger`'
        )

    def _send(self, ex: _Execution, now: float) -> None:
        """Send the keyframe's arm trajectory: its 'arm' phase starts."""
        plan = ex.plan
        ex.phase, ex.phase_end = 'arm', now + plan.trajectory.duration
        self.arm_pub.publish(joint_trajectory_message(self.arm_joints, plan.trajectory))
        self.get_logger().info(
            f'keyframe {ex.stamp.sec}.{ex.stamp.nanosec:09d}: {len(plan.waypoints) - 1} '
            f'segment(s), {plan.trajectory.duration:.2f} s, gripper -> '
            f'{plan.gripper_position:.2f}'
        )

    def _on_confirm(self, request, response):
        with self.lock:
            waiting = self.execution is not None and self.execution.phase == 'confirm'
        if waiting:
            self._confirmed.set()
        response.success = waiting
        response.message = 'confirmed' if waiting else 'no keyframe is waiting for confirmation'
        return response

    def _read_terminal(self) -> None:
        for _ in sys.stdin:  # each Enter confirms the keyframe waiting, if any
            self._on_confirm(None, Trigger.Response())

    def _confirm_phase(self, ex: _Execution, now: float) -> None:
        if now > ex.settle_deadline:
            self._finish(
                GoalStatus.STATUS_ABORTED, f'not confirmed within {self.confirm_timeout} s'
            )
            return
        if not self._confirmed.is_set():
            return
        # Planned before the wait: move only if the arm is still where the plan starts.
        try:
            q = self.joints.state(now)[0]
        except JointStateUnavailable as exc:
            self._finish(GoalStatus.STATUS_ABORTED, f'confirmed, but {exc}')
            return
        moved = float(np.max(np.abs(q - ex.plan.waypoints[0])))
        if moved > self.arrival_tolerance:
            self._finish(
                GoalStatus.STATUS_ABORTED,
                f'confirmed, but the arm moved {moved:.3f} '
                'rad since the plan; send the keyframe again',
            )
            return
        self._send(ex, now)

    def _tick(self) -> None:
        with self.lock:  # ordered with the estop thread
            now = self._now()
            for kind, stamp in self.pairer.expire(now):
                other = 'gripper' if kind == 'pose' else 'pose'
                self.get_logger().warn(
                    f'keyframe {stamp[0]}.{stamp[1]:09d}: {kind} without a '
                    f'{other} within {self.pair_timeout} s; dropped'
                )
            ex = self.execution
            if ex is not None and ex.phase == 'confirm':
                self._confirm_phase(ex, now)
                return
            if ex is None or now < ex.phase_end:
                return
            if ex.phase == 'arm':
                ex.phase, ex.settle_deadline = 'settle', now + self.settle_timeout
            if ex.phase == 'settle':
                error = float(np.max(np.abs(self._current_arm_joints() - ex.plan.goal)))
                if error <= self.arrival_tolerance:
                    ex.phase, ex.settle_deadline = 'gripper', now + self.gripper_timeout
                    target = ex.plan.gripper_position
                    if not self._gripper_already_at(target, now):
                        self.gripper_done = None
                        self.gripper.send(target)
                        ex.gripper_sent = True
                        ex.gripper_start = self.joints.other_position(GRIPPER_JOINT, now)
                elif now > ex.settle_deadline:
                    self._finish(
                        GoalStatus.STATUS_ABORTED,
                        f'arm did not reach the goal: joint error {error:.3f} rad',
                    )
                return
            if ex.phase == 'gripper':
                self._gripper_phase(ex, now)

    def _gripper_already_at(self, target: float, now: float) -> bool:
        if self.gripper_done is None or self.gripper_done[0] != target:
            return False
        reading = self.joints.other_position(GRIPPER_JOINT, now)
        return reading is not None and abs(reading - self.gripper_done[1]) <= 0.02

    def _gripper_phase(self, ex: _Execution, now: float) -> None:
        """Run the gripper phase: the keyframe ends on the gripper action's result, not a timer."""
        if not ex.gripper_sent:  # the gripper is at the target already
            self._finish(GoalStatus.STATUS_SUCCEEDED, None)
            return
        outcome = self.gripper.poll()
        if outcome is None:
            if now > ex.settle_deadline:
                self._finish(
                    GoalStatus.STATUS_ABORTED,
                    f'the gripper action '
                    f'{self.gripper.action_name} gave no result within '
                    f'{self.gripper_timeout} s',
                )
            return
        position, error = outcome
        if error:
            self._finish(GoalStatus.STATUS_ABORTED, error)
            return
        ok, what = gripper_outcome(ex.plan.gripper_position, position, ex.gripper_start)
        if ok:
            self.gripper_done = (ex.plan.gripper_position, position)
        self._finish(
            GoalStatus.STATUS_SUCCEEDED if ok else GoalStatus.STATUS_ABORTED,
            None if ok else what,
            detail=what,
        )

    def _finish(self, status: int, reason: str | None, detail: str | None = None) -> None:
        ex = self.execution
        self.execution = None
        self._publish_status(ex.stamp, ex.goal_id, status)
        name = {GoalStatus.STATUS_SUCCEEDED: 'SUCCEEDED'}.get(status, 'ABORTED')
        text = f'keyframe {ex.stamp.sec}.{ex.stamp.nanosec:09d} {name}'
        if reason:
            self.get_logger().warn(f'{text}: {reason}')
        else:
            self.get_logger().info(f'{text} ({detail})' if detail else text)

    def _publish_status(self, stamp: Time, goal_id: bytes, status: int) -> None:
        msg = GoalStatus(status=status)
        msg.goal_info.stamp = stamp
        msg.goal_info.goal_id.uuid = list(goal_id)
        with self.lock:  # the estop thread finishes executions too
            self.seen.record((stamp.sec, stamp.nanosec), goal_id, status)
            self.status_pub.publish(msg)


def main(args=None) -> int:
    """Entry point of `ros2 run xarm_motion trajectory`; exits 1 when it cannot start."""
    return run_node(TrajectoryNode, 'trajectory', args, threads=3)
