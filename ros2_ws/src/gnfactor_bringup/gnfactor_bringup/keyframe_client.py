"""Send keyframes to the motion node and wait for their outcome, from any rclpy node.

Used by the demo, the expert agent and tests: one pose + gripper pair per keyframe, with one
stamp, then the final GoalStatus on /gnfactor/keyframe/status (docs/interfaces.md). A keyframe
that got no status at all within `resend_period` is published again with its stamp, as `act`
does: the motion node runs a stamp once and answers repeats with its status.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Sequence

from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

FINAL = {
    GoalStatus.STATUS_SUCCEEDED: 'SUCCEEDED',
    GoalStatus.STATUS_ABORTED: 'ABORTED',
    GoalStatus.STATUS_CANCELED: 'CANCELED',
}


@dataclass
class KeyframeGoal:
    """A link_tcp target in link_base (m, quaternion xyzw) and the two gripper flags."""

    position: Sequence[float]
    quaternion: Sequence[float]
    gripper_open: bool = True
    ignore_collisions: bool = True


class KeyframeClient:
    """Publishes keyframes and collects statuses; thread-safe, needs a spinning executor."""

    def __init__(self, node: Node, resend_period: float = 1.0) -> None:
        self.node = node
        self.resend_period = resend_period  # s; 0: never publish a keyframe twice
        self._sent: dict[tuple[int, int], tuple[JointState, PoseStamped]] = {}
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pose_pub = node.create_publisher(PoseStamped, '/gnfactor/keyframe/pose', qos)
        self.gripper_pub = node.create_publisher(JointState, '/gnfactor/keyframe/gripper', qos)
        self._statuses: dict[tuple[int, int], int] = {}
        self._cond = threading.Condition()
        node.create_subscription(GoalStatus, '/gnfactor/keyframe/status', self._on_status, qos)

    def _on_status(self, msg: GoalStatus) -> None:
        key = (msg.goal_info.stamp.sec, msg.goal_info.stamp.nanosec)
        with self._cond:
            self._statuses[key] = msg.status
            self._cond.notify_all()

    def connected(self) -> bool:
        """Return True once the motion node subscribes to both keyframe topics."""
        return (
            self.pose_pub.get_subscription_count() > 0
            and self.gripper_pub.get_subscription_count() > 0
        )

    def send(self, goal: KeyframeGoal) -> tuple[int, int]:
        """Publish one keyframe stamped now; return its stamp (sec, nanosec)."""
        stamp = self.node.get_clock().now().to_msg()
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, 'link_base'
        p, q = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = map(float, goal.position)
        q.x, q.y, q.z, q.w = map(float, goal.quaternion)
        gripper = JointState(
            name=['gripper_open', 'ignore_collisions'],
            position=[float(goal.gripper_open), float(goal.ignore_collisions)],
        )
        gripper.header.stamp = stamp
        self.gripper_pub.publish(gripper)
        self.pose_pub.publish(pose)
        key = (stamp.sec, stamp.nanosec)
        with self._cond:
            self._sent[key] = (gripper, pose)
        return key

    def wait(self, key: tuple[int, int], timeout: float) -> str:
        """Block until keyframe `key` ends; return 'SUCCEEDED', 'ABORTED' or 'TIMEOUT'."""
        deadline = time.monotonic() + timeout
        resend_at = time.monotonic() + self.resend_period
        with self._cond:
            try:
                while self._statuses.get(key) not in FINAL:
                    now = time.monotonic()
                    if now >= deadline:
                        return 'TIMEOUT'
                    if self.resend_period > 0 and key not in self._statuses and key in self._sent:
                        if now >= resend_at:
                            gripper, pose = self._sent[key]
                            self.gripper_pub.publish(gripper)
                            self.pose_pub.publish(pose)
                            self.node.get_logger().warn(
                                f'keyframe {key[0]}.{key[1]:09d}: no status after '
                                f'{self.resend_period:.1f} s; published again, same stamp'
                            )
                            resend_at = now + self.resend_period
                        self._cond.wait(min(deadline, resend_at) - now)
                    else:
                        self._cond.wait(deadline - now)
                return FINAL[self._statuses[key]]
            finally:
                self._sent.pop(key, None)

    def execute(self, goal: KeyframeGoal, timeout: float = 30.0) -> str:
        """send() then wait(); the keyframe's final status name."""
        return self.wait(self.send(goal), timeout)
