"""`teleop`: maps the VIVE controller onto a TCP target for the servo node, and drives the recorder.

Grip = clutch (dead-man), trigger = gripper, menu = mark a keyframe, trackpad = start/stop an
episode. Thin ROS layer over vive_teleop.teleop_mapping; docs/interfaces.md, "Teleoperation".
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState, Joy, JoyFeedback, JoyFeedbackArray
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.contract import (
    EPISODE_EVENT,
    GRIPPER_CLOSED,
    GRIPPER_JOINT,
    GRIPPER_OPEN,
    JOINT_STATES,
    RECORDER_START,
    RECORDER_STOP,
    SERVO_GRIPPER,
    SERVO_TARGET,
    XARM6_JOINTS,
)
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import reliable
from gnfactor_common.throttle import ThrottledLogger, problem_key
from gnfactor_episodes.events import keyframe_event
from xarm_motion.kinematics import ArmKinematics

from .teleop_mapping import (
    ButtonLatch,
    ControllerSample,
    TeleopConfig,
    TeleopMapper,
    arm_joint_positions,
    check_joy,
    controller_pose,
    load_vr_calibration,
)

CALL_TIMEOUT = 5.0  # s before an unanswered recorder call is sent again


#: `teleop`'s parameters (config/teleop.yaml), all read at start-up.
TELEOP_PARAMETERS = {
    'vr_calibration_file': (
        '',
        "R_base_vr YAML from `calibrate`; '' = identity (VR axes = robot axes)",
    ),
    'scale': (1.0, 'robot motion per controller motion'),
    'workspace_min': ([0.05, -0.6, 0.0], 'TCP target box minimum, m, link_base'),
    'workspace_max': ([0.9, 0.6, 0.8], 'TCP target box maximum, m, link_base'),
    'max_jump': (0.05, 'controller step between samples treated as a glitch, m'),
    'urdf_path': ('', "robot URDF for the TCP anchor; '' = pybullet's xArm6"),
    'arm_joints': (list(XARM6_JOINTS), 'arm joints, base outwards'),
    'control_recorder': (True, 'trackpad starts/stops episodes through /recorder/*'),
    'frame_id': (
        'vive_standing',
        'frame /vive/controller/pose must be in (the vive node publishes it)',
    ),
    'log_throttle': (1.0, 'seconds between repeated log lines of one problem'),
}


class TeleopNode(Node):
    """Controller pose + buttons -> servo target, gripper, keyframe marks, episode control."""

    def __init__(self) -> None:
        super().__init__('teleop')
        p = declare_parameters(self, TELEOP_PARAMETERS)
        calibration = p['vr_calibration_file']
        scale = p['scale']
        ws_min = p['workspace_min']
        ws_max = p['workspace_max']
        jump = p['max_jump']
        urdf = p['urdf_path']
        joints = p['arm_joints']
        self.control_recorder = p['control_recorder']
        self.frame_id = p['frame_id']
        throttle = p['log_throttle']
        self.log = ThrottledLogger(self.get_logger(), throttle)
        # Last line of defence behind the input checks: an unforeseen exception is logged with
        # the topic and the node keeps running.
        self.guard = CallbackGuard(self.get_logger().error, throttle)
        g = self.guard.wrap
        R = load_vr_calibration(calibration) if calibration else np.eye(3)
        self.mapper = TeleopMapper(
            TeleopConfig(R, scale, np.asarray(ws_min, float), np.asarray(ws_max, float), jump)
        )
        self.kinematics = ArmKinematics(urdf or None, joints)
        self.joint_positions: dict[str, float] = {}
        self.joy: Joy | None = None
        self.buttons = ButtonLatch(presses=(1, 2))  # keyframe (menu), episode (trackpad)
        self.recording = False
        self.want_recording = False
        self.call_in_flight = False
        self._pending_call = None
        self.keyframes_marked = 0

        qos = reliable()
        self.target_pub = self.create_publisher(PoseStamped, SERVO_TARGET, qos)
        self.gripper_pub = self.create_publisher(JointState, SERVO_GRIPPER, qos)
        self.event_pub = self.create_publisher(String, EPISODE_EVENT, qos)
        self.haptic_pub = self.create_publisher(JoyFeedbackArray, '/vive/haptic', qos)
        self.start_client = self.create_client(Trigger, RECORDER_START)
        self.stop_client = self.create_client(Trigger, RECORDER_STOP)
        self.create_subscription(
            JointState, JOINT_STATES, g(JOINT_STATES, self._on_joint_state), qos
        )
        # Deep enough for 1 s of 90 Hz button states: presses must not be overwritten.
        self.create_subscription(
            Joy,
            '/vive/controller/joy',
            g('/vive/controller/joy', self._on_joy),
            reliable(depth=100),
        )
        self.create_subscription(
            PoseStamped, '/vive/controller/pose', g('/vive/controller/pose', self._on_pose), qos
        )
        self.get_logger().info(
            'teleop ready: hold grip to move, trigger closes the gripper, '
            'menu marks a keyframe, trackpad starts/stops an episode'
        )
        if self.control_recorder:
            self._recorder_timer = self.create_timer(
                0.5, g('recorder check timer', self._check_recorder)
            )
            self.create_timer(0.5, g('recorder retry timer', self._retry_lost_call))

    def _check_recorder(self) -> None:
        # Say once when the recorder's services are reachable (the episode button needs them).
        if self.start_client.service_is_ready() and self.stop_client.service_is_ready():
            self.get_logger().info('recorder services ready')
            self._recorder_timer.cancel()

    def _refuse(self, topic: str, kind: str, text: str) -> None:
        """Warn about a refused input, throttled per topic and problem."""
        self.log.log((topic, kind), f'{topic} refused: {text}')

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            values = arm_joint_positions(msg.name, msg.position, self.kinematics.joint_names)
        except ValueError as exc:
            # The last good positions stay; nothing of this message is used.
            self._refuse(
                '/joint_states', problem_key(str(exc)), f'{exc}; not used for the TCP anchor'
            )
            return
        self.joint_positions.update(values)

    def _on_joy(self, msg: Joy) -> None:
        try:
            check_joy(msg.axes, msg.buttons)
        except ValueError as exc:
            # No valid buttons = no clutch: hold until a good message (dead-man switch).
            self.joy = None
            self.mapper.hold()
            self._refuse('/vive/controller/joy', problem_key(str(exc)), f'{exc}; holding')
            return
        self.joy = msg
        self.buttons.add(msg.buttons)

    def _robot_tcp(self) -> np.ndarray | None:
        try:
            q = [self.joint_positions[j] for j in self.kinematics.joint_names]
        except KeyError:
            return None
        tcp = self.kinematics.fk(q)
        return tcp if np.all(np.isfinite(tcp)) else None

    def _on_pose(self, msg: PoseStamped) -> None:
        o, q = msg.pose.position, msg.pose.orientation
        problem = None
        if msg.header.frame_id != self.frame_id:
            problem = ('frame', f'frame_id {msg.header.frame_id[:80]!r} is not {self.frame_id!r}')
        else:
            try:
                pose = controller_pose([o.x, o.y, o.z], [q.x, q.y, q.z, q.w])
            except ValueError as exc:
                problem = (problem_key(str(exc)), str(exc))
        if problem:
            # Hold, and re-anchor at the next good sample: the target never jumps.
            self.mapper.hold()
            self._refuse('/vive/controller/pose', problem[0], f'{problem[1]}; holding')
            return
        joy, tcp = self.joy, self._robot_tcp()
        if joy is None:
            self.get_logger().warn(
                'no valid controller buttons on /vive/controller/joy: holding',
                throttle_duration_sec=2.0,
            )
            return
        if tcp is None:
            self.get_logger().warn('no /joint_states yet: holding', throttle_duration_sec=2.0)
            return
        b = self.buttons.take()
        sample = ControllerSample(
            msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
            pose,
            valid=bool(b[3]),
            connected=bool(b[4]),
            grip=bool(b[0]),
            trigger=float(joy.axes[0]),
            keyframe_button=bool(b[1]),
            episode_button=bool(b[2]),
        )
        out = self.mapper.update(sample, tcp)
        if out.warning:
            self.get_logger().warn(f'teleop holding: {out.warning}', throttle_duration_sec=1.0)
        if out.target is not None:
            target = PoseStamped()
            target.header.stamp, target.header.frame_id = msg.header.stamp, 'link_base'
            p = target.pose.position
            p.x, p.y, p.z = map(float, out.target[:3, 3])
            r = target.pose.orientation
            r.x, r.y, r.z, r.w = map(float, Rotation.from_matrix(out.target[:3, :3]).as_quat())
            self.target_pub.publish(target)
        if out.gripper_closed is not None:
            grip = JointState(
                name=[GRIPPER_JOINT],
                position=[GRIPPER_CLOSED if out.gripper_closed else GRIPPER_OPEN],
            )
            grip.header.stamp = msg.header.stamp
            self.gripper_pub.publish(grip)
        if out.at_bound:
            self._pulse(0.5)
        if out.mark_keyframe:
            self.event_pub.publish(
                String(
                    data=keyframe_event(
                        self.keyframes_marked,
                        source='teleop',
                        time=self.get_clock().now().seconds_nanoseconds(),
                    )
                )
            )
            self.keyframes_marked += 1
            self._pulse(1.0)
        if out.toggle_episode and self.control_recorder:
            self._toggle_episode()

    def _pulse(self, intensity: float) -> None:
        self.haptic_pub.publish(
            JoyFeedbackArray(
                array=[JoyFeedback(type=JoyFeedback.TYPE_RUMBLE, id=0, intensity=float(intensity))]
            )
        )

    def _toggle_episode(self) -> None:
        # The button sets the wanted state; calls are issued one at a time until the recorder
        # matches it, so a press while a slow start/stop is in flight is not lost or doubled.
        self.want_recording = not self.want_recording
        self._sync_recorder()

    def _sync_recorder(self) -> None:
        if self.call_in_flight or self.want_recording == self.recording:
            return
        client = self.start_client if self.want_recording else self.stop_client
        if not client.service_is_ready():
            self.get_logger().error(f'{client.srv_name} is not available: is `record` running?')
            self.want_recording = self.recording
            return
        self.call_in_flight = True
        future = client.call_async(Trigger.Request())
        self._pending_call = (client, future, time.monotonic())
        future.add_done_callback(
            self.guard.wrap(
                f'{client.srv_name} reply', lambda f, c=client: self._on_episode_reply(c, f)
            )
        )

    def _retry_lost_call(self) -> None:
        # A request sent while discovery is still settling can be lost (DDS services): give
        # up on a call unanswered for CALL_TIMEOUT s and send it again.
        pending = self._pending_call
        if not self.call_in_flight or pending is None:
            return
        client, future, sent = pending
        if time.monotonic() - sent < CALL_TIMEOUT or future.done():
            return
        client.remove_pending_request(future)
        self.get_logger().warn(f'{client.srv_name}: no answer in {CALL_TIMEOUT:.0f} s; retrying')
        self.call_in_flight = False
        self._sync_recorder()

    def _on_episode_reply(self, client, future) -> None:
        if future.cancelled() or self._pending_call is None or future is not self._pending_call[1]:
            return  # an abandoned (retried) call
        self.call_in_flight = False
        self._pending_call = None
        reply = future.result()
        if (
            reply is not None
            and not reply.success
            and reply.message.startswith(
                'already recording' if client is self.start_client else 'not recording'
            )
        ):
            reply.success = True  # a retried call whose first try did arrive
        if reply is None or not reply.success:
            self.get_logger().error(
                f'{client.srv_name} failed: {reply.message if reply else future.exception()}'
            )
            self.want_recording = self.recording
            return
        self.recording = client is self.start_client
        if self.recording:
            self.keyframes_marked = 0
        self.get_logger().info(f'{client.srv_name}: {reply.message}')
        self._pulse(1.0)
        self._sync_recorder()


def main(args=None) -> int:
    """Entry point of `ros2 run vive_teleop teleop`; exits 1 when it cannot start."""
    return run_node(TeleopNode, 'teleop', args)
