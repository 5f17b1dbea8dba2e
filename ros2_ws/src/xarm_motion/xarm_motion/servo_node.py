"""`servo`: follow a streamed link_tcp target (teleoperation) with IK and Ruckig online.

Thin ROS layer over xarm_motion.servo; topics and rules in docs/interfaces.md ("Servo mode").
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from gnfactor_common.contract import (
    ESTOP,
    GRIPPER_CLOSED,
    GRIPPER_JOINT,
    JOINT_STATES,
    SERVO_GRIPPER,
    SERVO_TARGET,
)
from gnfactor_common.geometry import pose_matrix
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import LATCHED, reliable
from gnfactor_common.stamps import stamp_seconds

from .joint_state_monitor import JointStateMonitor, JointStateUnavailable
from .keyframe_execution import KeyframeRejected, validate_pose
from .ros_common import GripperActionClient, declare_robot, hold_message, joint_trajectory_message
from .servo import ServoController, ServoRejected

#: `servo`'s own parameters (config/servo.yaml), besides ros_common.ROBOT_PARAMETERS.
SERVO_PARAMETERS = {
    'stale_timeout': (0.2, 'brake when no target came for this long, s'),
    'max_joint_state_age': (0.5, 'refuse targets on older state, s'),
    'max_joint_jump': (0.5, 'refuse a target needing a larger joint step, rad'),
}


class ServoNode(Node):
    """Streams short joint trajectories that follow /gnfactor/servo/target."""

    def __init__(self) -> None:
        super().__init__('servo')
        robot = declare_robot(self)
        p = declare_parameters(self, SERVO_PARAMETERS)
        self.stale_timeout = p['stale_timeout']
        self.max_state_age = p['max_joint_state_age']
        self.servo = ServoController(
            robot.kinematics, robot.limits, max_joint_jump=p['max_joint_jump']
        )
        self.workspace = robot.workspace
        self.arm_joints = list(robot.kinematics.joint_names)
        self.joints = JointStateMonitor(
            self.arm_joints, robot.plausible_velocity, max_age=self.max_state_age
        )
        self.last_target_time: float | None = None
        self.active = False
        self.estop = False
        self.gripper_target: float | None = None
        self.latencies: list[float] = []

        self.arm_pub = self.create_publisher(JointTrajectory, robot.arm_topic, reliable())
        self.gripper = GripperActionClient(self, robot.gripper_action)
        self.create_subscription(JointState, JOINT_STATES, self._on_joint_state, reliable())
        self.create_subscription(PoseStamped, SERVO_TARGET, self._on_target, reliable())
        self.create_subscription(JointState, SERVO_GRIPPER, self._on_gripper, reliable())
        self.create_subscription(Bool, ESTOP, self._on_estop, LATCHED)
        self.create_timer(0.02, self._watchdog)
        self.get_logger().info(f'servo ready: /gnfactor/servo/target -> {robot.arm_topic}')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_joint_state(self, msg: JointState) -> None:
        refused = self.joints.update(
            msg.name, msg.position, msg.velocity, self._now(), stamp_seconds(msg.header.stamp)
        )
        if refused:
            self.get_logger().error(
                f'/joint_states sample refused: {refused}', throttle_duration_sec=1.0
            )

    def _refuse(self, what: str) -> None:
        self.get_logger().warn(f'servo target ignored: {what}', throttle_duration_sec=1.0)

    def _on_target(self, msg: PoseStamped) -> None:
        received = time.perf_counter()
        now = self._now()
        if self.estop:
            return self._refuse('estop is active')
        o, q = msg.pose.position, msg.pose.orientation
        try:
            measured = self.joints.state(now)[0]
            position, quat = validate_pose(
                msg.header.frame_id, (o.x, o.y, o.z), (q.x, q.y, q.z, q.w), self.workspace
            )
            if not self.active:
                # (Re)start from the measured joints, at rest.
                self.servo.reset(measured)
            target = pose_matrix(position, quat)
            trajectory = self.servo.follow(target, now)
        except (KeyframeRejected, ServoRejected, JointStateUnavailable, ValueError) as exc:
            return self._refuse(str(exc))
        self.arm_pub.publish(joint_trajectory_message(self.arm_joints, trajectory))
        self.active = True
        self.last_target_time = now
        self.latencies.append(time.perf_counter() - received)
        if len(self.latencies) >= 500:
            lat = np.array(self.latencies) * 1e3
            self.get_logger().info(
                f'servo: target -> trajectory median {np.median(lat):.2f} ms, '
                f'p99 {np.percentile(lat, 99):.2f} ms (last 500)'
            )
            self.latencies.clear()

    def _on_gripper(self, msg: JointState) -> None:
        values = dict(zip(msg.name, msg.position))
        target = values.get(GRIPPER_JOINT)
        if target is None or not np.isfinite(target) or self.estop:
            return self._refuse(f'/gnfactor/servo/gripper needs a finite {GRIPPER_JOINT}')
        target = float(np.clip(target, 0.0, GRIPPER_CLOSED))
        if self.gripper_target is not None and abs(target - self.gripper_target) < 1e-3:
            return
        self.gripper_target = target
        self.gripper.send(target)

    def _on_estop(self, msg: Bool) -> None:
        if msg.data and not self.estop:
            # A hold point (an empty trajectory is dropped by the JTC): where the stream has
            # the arm now, the commanded state the controller is following.
            try:
                hold = self.joints.state(self._now())[0]
            except JointStateUnavailable:
                hold = (
                    self.servo.commanded_state(self._now())[0]
                    if self.servo.started
                    else np.nan_to_num(self.joints.latest())
                )
            self.arm_pub.publish(hold_message(self.arm_joints, hold))
            self.active = False
            self.get_logger().warn('ESTOP: arm held; servo targets refused')
        elif not msg.data and self.estop:
            self.get_logger().info('estop released')
        self.estop = bool(msg.data)

    def _watchdog(self) -> None:
        outcome = self.gripper.poll()
        if outcome is not None and outcome[1] and self.gripper_target is not None:
            self.gripper_target = None  # send the next request again
            self.get_logger().error(f'gripper: {outcome[1]}', throttle_duration_sec=1.0)
        if not self.active or self.last_target_time is None:
            return
        if self._now() - self.last_target_time > self.stale_timeout:
            self.arm_pub.publish(
                joint_trajectory_message(self.arm_joints, self.servo.brake(self._now()))
            )
            self.active = False
            self.get_logger().warn(f'servo stream stale (> {self.stale_timeout} s): braking')


def main(args=None) -> int:
    """Entry point of `ros2 run xarm_motion servo`; exits 1 when it cannot start."""
    return run_node(ServoNode, 'servo', args)
