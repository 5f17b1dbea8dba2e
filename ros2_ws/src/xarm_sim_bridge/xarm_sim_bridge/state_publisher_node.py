"""`state_publisher`: robot_state_publisher for this project, plus the calibrated camera frames.

`ros2 run xarm_sim_bridge state_publisher [--ros-args -p calibration_file:=PATH]`. The model
and the transforms are computed in `xarm_sim_bridge.robot_model` (no ROS); this node converts
messages. Topics and QoS (docs/interfaces.md, "TF and the robot model"):
- /joint_states in (best effort, depth 10, as robot_state_publisher's SensorDataQoS: matches
  reliable and best-effort publishers);
- /tf out (tf2_msgs/TFMessage, reliable, volatile, depth 100 = tf2_ros's
  DynamicBroadcasterQoS): one message per accepted joint state, every movable joint named in
  it plus the mimic joints of the named masters, stamped with the joint state's stamp, at most
  `publish_frequency` per joint (robot_state_publisher's rule);
- /tf_static out (reliable, transient local, depth 1 = tf2_ros's StaticBroadcasterQoS): one
  message holding every fixed joint of the URDF and the camera edges, sent again whole when the
  calibration changes (a latched depth-1 topic keeps only the last message);
- /robot_description out (std_msgs/String, the URDF text; reliable, transient local, depth 1).
Transforms: metres, quaternions x, y, z, w, T_parent_child (header.frame_id = parent link).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.contract import BASE_FRAME, JOINT_STATES
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import LATCHED, best_effort, reliable
from gnfactor_common.throttle import ThrottledLogger
from gnfactor_perception.calibration import CalibrationError, load_camera_extrinsics

from .robot_model import (
    ROS_URDF_RELATIVE,
    JointStateError,
    RobotModel,
    RobotModelError,
    camera_frame_names,
    camera_transforms,
    homogeneous,
    joint_positions,
    matrix_quaternion,
    quaternion_matrix,
)

TF_QOS = reliable(depth=100)  # tf2_ros's DynamicBroadcasterQoS
LATCHED_QOS = LATCHED  # tf2_ros's StaticBroadcasterQoS
JOINT_STATE_QOS = best_effort(depth=10)  # robot_state_publisher's SensorDataQoS


def default_urdf_path() -> Path:
    """Return the installed ROS URDF: share/xarm_sim_bridge/urdf/xarm6_with_gripper.urdf."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory('xarm_sim_bridge')) / ROS_URDF_RELATIVE


def transform_msg(parent: str, child: str, T: np.ndarray, stamp) -> TransformStamped:
    """TransformStamped of T_parent_child (4x4, m)."""
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent
    msg.child_frame_id = child
    t = msg.transform.translation
    t.x, t.y, t.z = (float(v) for v in T[:3, 3])
    q = msg.transform.rotation
    q.x, q.y, q.z, q.w = (float(v) for v in matrix_quaternion(T[:3, :3]))
    return msg


#: `state_publisher`'s parameters, all read at start-up.
STATE_PUBLISHER_PARAMETERS = {
    'urdf_path': (
        '',
        "robot URDF; '' = share/xarm_sim_bridge/urdf/xarm6_with_gripper.urdf "
        '(package:// mesh URIs, link_tcp)',
    ),
    'publish_frequency': (
        20.0,
        'most /tf messages per joint and second of joint-state stamp time,'
        " Hz (robot_state_publisher's rule); 0 = every message",
    ),
    'ignore_timestamp': (
        False,
        "publish every joint state, whatever its stamp (robot_state_publisher's parameter)",
    ),
    'joint_state_topic': (JOINT_STATES, 'sensor_msgs/JointState input'),
    'calibration_file': (
        '/tmp/gnfactor_sim/camera_calibration.yaml',
        'camera extrinsics (link_base <- colour optical frame, docs/interfaces.md'
        ' "Camera calibration file")',
    ),
    'publish_camera': (True, 'publish the camera frames on /tf_static'),
    'publish_robot': (
        True,
        'publish the robot (/tf from /joint_states, its fixed joints on '
        '/tf_static, /robot_description); false on the real arm, where '
        "xarm_description's robot_state_publisher does (then only the camera "
        'frames come from here)',
    ),
    'camera_name': (
        'camera',
        "realsense2_camera's camera_name: frames <name>_link, "
        '<name>_color_frame, <name>_color_optical_frame',
    ),
    'camera_optical_frames': (
        True,
        'also publish <name>_link -> <name>_color_frame -> '
        '<name>_color_optical_frame (the sim); false on the robot, '
        'where realsense2_camera publishes them (then only link_base '
        '-> <name>_link comes from here)',
    ),
    'camera_link_to_color': (
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        '<name>_color_frame in <name>_link: x, y, z (m), qx, qy, qz, qw; '
        "identity in the sim; on the robot the driver's factory extrinsics "
        '(tf2_echo camera_link camera_color_frame)',
    ),
    'camera_parent_frame': (BASE_FRAME, 'parent of <name>_link (the calibration is in link_base)'),
    'calibration_check_period': (1.0, 'how often the calibration file is checked for changes, s'),
    'log_throttle': (5.0, 'seconds between repeats of one error'),
}


class StatePublisherNode(Node):
    """/joint_states -> /tf; fixed joints, the camera -> /tf_static; URDF -> /robot_description."""

    def __init__(self) -> None:
        super().__init__('state_publisher')
        p = declare_parameters(self, STATE_PUBLISHER_PARAMETERS)
        urdf_path = p['urdf_path']
        self.publish_frequency = p['publish_frequency']
        self.ignore_timestamp = p['ignore_timestamp']
        joint_topic = p['joint_state_topic']
        self.calibration_file = p['calibration_file']
        self.publish_camera = p['publish_camera']
        self.publish_robot = p['publish_robot']
        self.camera_name = p['camera_name']
        self.camera_optical_frames = p['camera_optical_frames']
        link_color = p['camera_link_to_color']
        self.base_frame = p['camera_parent_frame']
        self.calibration_period = p['calibration_check_period']
        self.log_period = p['log_throttle']

        self.log = ThrottledLogger(self.get_logger(), self.log_period)
        self.guard = CallbackGuard(self.get_logger().error, self.log_period)
        path = Path(urdf_path) if urdf_path else default_urdf_path()
        self.urdf_text = path.read_text()
        self.model = RobotModel(self.urdf_text)
        self.model_joints = self.model.movable_joints
        values = np.asarray(link_color, float)
        if (
            values.shape != (7,)
            or not np.all(np.isfinite(values))
            or abs(np.linalg.norm(values[3:]) - 1.0) > 1e-3
        ):
            raise ValueError(
                f'camera_link_to_color must be 7 finite numbers x, y, z, qx, qy, qz, '
                f'qw with a unit quaternion, got {list(link_color)}'
            )
        self.T_link_color = homogeneous(quaternion_matrix(values[3:]), values[:3])

        self.tf_pub = self.create_publisher(TFMessage, '/tf', TF_QOS)
        self.static_pub = self.create_publisher(TFMessage, '/tf_static', LATCHED_QOS)
        now = self.get_clock().now().to_msg()
        self.robot_static: list[TransformStamped] = []
        if self.publish_robot:
            self.description_pub = self.create_publisher(String, '/robot_description', LATCHED_QOS)
            self.description_pub.publish(String(data=self.urdf_text))
            self.robot_static = [
                transform_msg(parent, child, T, now)
                for parent, child, T in self.model.fixed_transforms()
            ]
        self.camera_static: list[TransformStamped] = []
        self._calibration_seen = None  # (mtime_ns, size) of the file last read successfully
        self._publish_static()
        self._last_publish: dict[str, int] = {}  # joint -> stamp (ns) of its last /tf
        if self.publish_robot:
            self.create_subscription(
                JointState,
                joint_topic,
                self.guard.wrap(joint_topic, self._on_joint_state),
                JOINT_STATE_QOS,
            )
        if self.publish_camera:
            self._check_calibration()
            self.create_timer(
                self.calibration_period,
                self.guard.wrap('calibration timer', self._check_calibration),
            )
        self.joint_topic = joint_topic
        robot = (
            f'{path} ({len(self.model_joints)} movable joints, {len(self.robot_static)} fixed)'
            if self.publish_robot
            else 'off (robot_state_publisher has it)'
        )
        self.get_logger().info(
            f'state_publisher ready: robot {robot}, camera '
            f'{"from " + self.calibration_file if self.publish_camera else "off"}'
        )

    # --- /tf ---------------------------------------------------------------------------
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            positions = joint_positions(msg.name, msg.position, self.model_joints)
        except JointStateError as exc:
            self.log.log(f'{self.joint_topic} {exc.problem}', f'{self.joint_topic}: {exc}', 'error')
            return
        if not positions:
            return
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.ignore_timestamp:
            self._last_publish.clear()
        if any(stamp_ns < self._last_publish.get(n, -1) for n in positions):
            # Stamps went back (a bag replayed from the start, a reset clock): start afresh.
            self._last_publish.clear()
        least_recent = min(self._last_publish.get(n, -1) for n in positions)
        interval_ns = int(1e9 / self.publish_frequency) if self.publish_frequency > 0 else 0
        if least_recent >= 0 and stamp_ns < least_recent + interval_ns:
            return
        transforms = [
            transform_msg(parent, child, T, msg.header.stamp)
            for parent, child, T in self.model.moving_transforms(positions)
        ]
        self.tf_pub.publish(TFMessage(transforms=transforms))
        for name in positions:
            self._last_publish[name] = stamp_ns

    # --- /tf_static ----------------------------------------------------------------------
    def _publish_static(self) -> None:
        transforms = self.robot_static + self.camera_static
        if not transforms:
            # Nothing yet (publish_robot false, calibration not read): an empty latched message
            # would be what a late subscriber gets until the camera comes.
            return
        self.static_pub.publish(TFMessage(transforms=transforms))

    def _check_calibration(self) -> None:
        path = Path(self.calibration_file)
        try:
            st = path.stat()
            seen = (st.st_mtime_ns, st.st_size)
        except OSError:
            seen = None
        if seen is not None and seen == self._calibration_seen:
            return  # unchanged since it was last read successfully
        try:
            T_base_optical = load_camera_extrinsics(path)
            child = (yaml.safe_load(path.read_text()) or {}).get('child_frame')
            expected = camera_frame_names(self.camera_name)[2]
            if child is not None and child != expected:
                raise CalibrationError(
                    f'{path}: child_frame is {child!r}, but camera_name '
                    f'{self.camera_name!r} makes the optical frame {expected}'
                )
        except (CalibrationError, OSError, yaml.YAMLError) as exc:
            # Read again at every check until it is good; the error is throttled.
            kept = (
                '; the camera frames published before are kept'
                if self.camera_static
                else '; no camera frames are published until it can be read'
            )
            self.log.log(
                f'calibration {type(exc).__name__}',
                f'calibration_file: {exc}{kept} (checked every {self.calibration_period:g} s)',
                'error',
            )
            return
        self._calibration_seen = seen
        now = self.get_clock().now().to_msg()
        self.camera_static = [
            transform_msg(parent, child_frame, T, now)
            for parent, child_frame, T in camera_transforms(
                T_base_optical,
                self.base_frame,
                self.camera_name,
                self.T_link_color,
                self.camera_optical_frames,
            )
        ]
        self._publish_static()
        self.get_logger().info(
            f'camera frames from {path}: '
            + ', '.join(f'{m.header.frame_id} -> {m.child_frame_id}' for m in self.camera_static)
        )


def main(args=None) -> int:
    """Entry point of `ros2 run xarm_sim_bridge state_publisher`; exits 1 when it cannot start."""
    return run_node(
        StatePublisherNode,
        'state_publisher',
        args,
        startup_errors=(OSError, RobotModelError, ValueError),
    )
