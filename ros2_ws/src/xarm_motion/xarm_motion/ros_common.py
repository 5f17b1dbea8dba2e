"""ROS plumbing shared by the `trajectory` and `servo` nodes (no node of its own).

- the robot parameters: ROBOT_PARAMETERS (config/trajectory.yaml's `/**` section) and
  declare_robot, which declares them and builds the RobotSetup (arm model, joint limits,
  workspace, controller topic, gripper action and timeout, plausible joint velocity);
- the arm's messages: joint_trajectory_message (a sampled trajectory) and hold_message (the
  controller's stop), with to_duration;
- GripperActionClient: the polled client of xarm_api's control_msgs/GripperCommand action;
- planned_path_markers: the RViz markers of a planned TCP path.

The nodes take topic and action names, QoS, parameter declaration and their entry point
(run_node) from gnfactor_common.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from control_msgs.action import GripperCommand
from geometry_msgs.msg import Point
from rclpy.action import ActionClient
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from gnfactor_common.contract import BASE_FRAME, GRIPPER_ACTION, GRIPPER_CLOSED, XARM6_JOINTS
from gnfactor_common.parameters import declare_parameters

from .keyframe_execution import Workspace
from .kinematics import XARM_GRIPPER_TCP_OFFSET, ArmKinematics
from .trajectory_planning import JointLimits, SampledTrajectory


@dataclass
class RobotSetup:
    """The arm model, limits, workspace and controller topics from the node's parameters."""

    kinematics: ArmKinematics
    limits: JointLimits
    workspace: Workspace
    arm_topic: str
    gripper_action: str
    gripper_timeout: float  # s
    plausible_velocity: float  # rad/s, the hardware's joint speed limit


#: The robot parameters of every motion node (`trajectory`, `servo`; config/trajectory.yaml's
#: `/**` section), radians, metres and seconds in link_base.
ROBOT_PARAMETERS = {
    'urdf_path': ('', "robot URDF; '' = the xArm6 with gripper of pybullet"),
    'arm_joints': (list(XARM6_JOINTS), 'arm joints, base outwards (joint1..joint7 for an xArm7)'),
    'tcp_parent_link': ('xarm_gripper_base_link', 'link the TCP is fixed to'),
    'tcp_offset': (list(XARM_GRIPPER_TCP_OFFSET), 'TCP offset in that link, m'),
    'controller_name': (
        'xarm6_traj_controller',
        'arm JointTrajectoryController (xarm7_traj_controller for an xArm7)',
    ),
    'gripper_action_name': (GRIPPER_ACTION, "xarm_api's control_msgs/GripperCommand action"),
    'max_velocity': (2.14, 'joint velocity limit, rad/s (xArm MoveIt)'),
    'plausible_velocity': (
        3.14,
        'fastest a joint can really move (the xArm URDF limit, '
        '180 deg/s), rad/s: /joint_states implying more (x1.5) are '
        'refused',
    ),
    'max_acceleration': (10.0, 'joint acceleration limit, rad/s^2'),
    'max_jerk': (50.0, 'joint jerk limit, rad/s^3'),
    'workspace_min': ([0.05, -0.6, -0.02], 'TCP workspace box minimum, m, link_base'),
    'workspace_max': ([0.9, 0.6, 0.8], 'TCP workspace box maximum, m, link_base'),
    'gripper_timeout': (
        15.0,
        'a gripper goal without a result this long aborts, s (xarm_api '
        'answers within ~1 s of the gripper stopping, at most ~10 s)',
    ),
    'speed_scale': (
        1.0,
        'fraction (0..1] of max_velocity, max_acceleration and max_jerk used; '
        '0.25 for first runs on a real arm',
    ),
}


def declare_robot(node: Node) -> RobotSetup:
    """Declare ROBOT_PARAMETERS on `node` and build the arm model, limits and workspace."""
    p = declare_parameters(node, ROBOT_PARAMETERS)
    scale = p['speed_scale']
    if not 0.0 < scale <= 1.0:
        raise ValueError(f'speed_scale must be in (0, 1], got {scale}')
    kinematics = ArmKinematics(
        p['urdf_path'] or None, p['arm_joints'], p['tcp_parent_link'], p['tcp_offset']
    )
    return RobotSetup(
        kinematics,
        JointLimits.uniform(
            kinematics.dof,
            p['max_velocity'] * scale,
            p['max_acceleration'] * scale,
            p['max_jerk'] * scale,
        ),
        Workspace(np.asarray(p['workspace_min'], float), np.asarray(p['workspace_max'], float)),
        f'/{p["controller_name"]}/joint_trajectory',
        p['gripper_action_name'],
        p['gripper_timeout'],
        p['plausible_velocity'],
    )


def to_duration(seconds: float) -> Duration:
    """builtin_interfaces/Duration from seconds (nanosec always below 1e9)."""
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return Duration(sec=sec, nanosec=nanosec)


def joint_trajectory_message(joint_names, trajectory: SampledTrajectory) -> JointTrajectory:
    """JointTrajectory (stamp 0 = start on receipt) with positions, velocities, accelerations."""
    msg = JointTrajectory(joint_names=list(joint_names))
    for t, p, v, a in zip(
        trajectory.times, trajectory.positions, trajectory.velocities, trajectory.accelerations
    ):
        msg.points.append(
            JointTrajectoryPoint(
                positions=p.tolist(),
                velocities=v.tolist(),
                accelerations=a.tolist(),
                time_from_start=to_duration(float(t)),
            )
        )
    return msg


def hold_message(joint_names, positions) -> JointTrajectory:
    """Return the stop a Jazzy JointTrajectoryController accepts.

    One point at `positions` (rad), zero velocities, time_from_start 0, stamp 0, i.e. the
    controller's own set_hold_position message (joint_trajectory_controller.cpp). An empty
    JointTrajectory is dropped by it ("Empty trajectory received") and the arm would keep moving.
    """
    return JointTrajectory(
        joint_names=list(joint_names),
        points=[
            JointTrajectoryPoint(
                positions=[float(x) for x in positions],
                velocities=[0.0] * len(joint_names),
                time_from_start=to_duration(0.0),
            )
        ],
    )


class GripperActionClient:
    """Drives the gripper through xarm_api's control_msgs/GripperCommand action, polled.

    One goal at a time: `send(position)` then `poll()` from a timer until it returns the outcome.

    Polled rather than chained future callbacks: under rclpy's executors a done-callback can
    run seconds after the result arrived, and a keyframe's end must not wait for that.
    """

    def __init__(self, node: Node, action_name: str) -> None:
        self.node = node
        self.action_name = action_name
        self.client = ActionClient(node, GripperCommand, action_name)
        self._goal_future = None
        self._result_future = None
        self._goal_handle = None
        self._outcome: tuple[float | None, str | None] | None = None

    def send(self, position: float) -> None:
        """Send a goal (drive_joint rad, 0 = open, 0.85 = closed), replacing the one polled."""
        self._goal_future = self._result_future = self._goal_handle = None
        self._outcome = None
        if not (0.0 <= position <= GRIPPER_CLOSED):
            self._outcome = (None, f'gripper target {position} outside 0..{GRIPPER_CLOSED} rad')
        elif not self.client.server_is_ready():
            self._outcome = (None, f'gripper action server {self.action_name} not available')
        else:
            goal = GripperCommand.Goal()
            goal.command.position = float(position)
            goal.command.max_effort = 0.0  # xarm_api ignores it
            self._goal_future = self.client.send_goal_async(goal)

    def poll(self) -> tuple[float | None, str | None] | None:
        """Return None while the goal runs, then (final position rad, None) or (None, what failed).

        What failed: no server, goal rejected, goal ended without SUCCEEDED.
        """
        if (
            self._outcome is None
            and self._result_future is None
            and self._goal_future is not None
            and self._goal_future.done()
        ):
            handle = self._goal_future.result()
            if handle is None or not handle.accepted:
                self._outcome = (None, f'gripper goal rejected by {self.action_name}')
            else:
                self._goal_handle = handle
                self._result_future = handle.get_result_async()
        if self._outcome is None and self._result_future is not None and self._result_future.done():
            response = self._result_future.result()
            if response is None or response.status != GoalStatus.STATUS_SUCCEEDED:
                status = None if response is None else response.status
                self._outcome = (
                    None,
                    f'gripper goal ended with status {status} (xarm_api '
                    'cancels a goal on a gripper error)',
                )
            else:
                self._outcome = (float(response.result.position), None)
        return self._outcome

    def cancel(self) -> None:
        """Ask to cancel the running goal (xarm_api accepts and ignores it: the move goes on)."""
        if self._goal_handle is not None and self._outcome is None:
            self._goal_handle.cancel_goal_async()


def planned_path_markers(path: np.ndarray, stamp) -> MarkerArray:
    """Return the RViz markers of a planned motion (no moveit_msgs).

    ns `planned_path` id 0, a LINE_STRIP of the TCP positions `path` ([N, 3] m, link_base), and
    id 1, a SPHERE at its end.
    """
    line = Marker(ns='planned_path', id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    line.header.frame_id, line.header.stamp = BASE_FRAME, stamp
    line.scale.x = 0.005
    line.color.r, line.color.g, line.color.b, line.color.a = 0.1, 0.8, 1.0, 1.0
    line.pose.orientation.w = 1.0
    line.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in path]
    end = Marker(ns='planned_path', id=1, type=Marker.SPHERE, action=Marker.ADD)
    end.header = line.header
    end.scale.x = end.scale.y = end.scale.z = 0.02
    end.color.r, end.color.g, end.color.b, end.color.a = 1.0, 0.5, 0.0, 1.0
    end.pose.orientation.w = 1.0
    end.pose.position.x, end.pose.position.y, end.pose.position.z = map(float, path[-1])
    return MarkerArray(markers=[line, end])
