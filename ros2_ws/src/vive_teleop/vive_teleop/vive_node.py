"""`vive`: publishes a VIVE controller's pose and buttons (OpenVR, or a replay file).

Topics (docs/interfaces.md, "Teleoperation"): /vive/controller/pose (geometry_msgs/PoseStamped,
frame vive_standing, y up), /vive/controller/joy (sensor_msgs/Joy: axes [trigger], buttons
[grip, keyframe, episode, pose_valid, connected]); haptic pulses from /vive/haptic
(sensor_msgs/JoyFeedbackArray, intensity 0..1 of the longest pulse).
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Joy, JoyFeedback, JoyFeedbackArray

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import reliable
from gnfactor_common.throttle import ThrottledLogger

from .controller_device import OpenVRDevice, ReplayDevice

MAX_PULSE_S = 0.004


#: `vive`'s parameters (config/teleop.yaml), all read at start-up.
VIVE_PARAMETERS = {
    'device': ('openvr', "'openvr' (SteamVR) or 'replay' (replay_file)"),
    'replay_file': ('', 'CSV controller trajectory for device:=replay'),
    'loop': (False, 'replay: start again at the end'),
    'rate': (90.0, 'publish rate, Hz (>= 60)'),
    'frame_id': ('vive_standing', 'frame of the published poses'),
    'log_throttle': (1.0, 'seconds between repeated log lines of one problem'),
    'replay_start_delay': (
        1.0,
        'replay: s to wait after teleop subscribed before the replay starts',
    ),
}


class ViveNode(Node):
    """Polls the controller device at `rate` Hz and publishes it."""

    def __init__(self) -> None:
        super().__init__('vive')
        p = declare_parameters(self, VIVE_PARAMETERS)
        device = p['device']
        replay_file = p['replay_file']
        loop = p['loop']
        rate = p['rate']
        self.frame_id = p['frame_id']
        throttle = p['log_throttle']
        if not 1.0 <= rate <= 1000.0:
            raise ValueError(f'parameter rate = {rate} Hz is out of range [1, 1000]')
        self.log = ThrottledLogger(self.get_logger(), throttle)
        # Last line of defence behind the input checks: an unforeseen exception is logged with
        # the topic and the node keeps running.
        self.guard = CallbackGuard(self.get_logger().error, throttle)
        self._pending_pulse = 0.0  # strongest haptic intensity asked for since the last tick
        if device == 'replay':
            self.device = ReplayDevice(replay_file, loop=loop)
        elif device == 'openvr':
            self.device = OpenVRDevice()
        else:
            raise ValueError(f"device must be 'openvr' or 'replay', got {device!r}")
        qos = reliable()
        self.pose_pub = self.create_publisher(PoseStamped, '/vive/controller/pose', qos)
        # Deep: a button press must reach teleop even when it falls behind for a moment.
        self.joy_pub = self.create_publisher(Joy, '/vive/controller/joy', reliable(depth=100))
        self.create_subscription(
            JoyFeedbackArray, '/vive/haptic', self.guard.wrap('/vive/haptic', self._on_haptic), qos
        )
        # A replay's early button presses (start the episode at 0.5 s) were lost when teleop
        # had not matched this publisher yet: discovery is not symmetric, so the replay starts
        # `replay_start_delay` s after teleop's subscriptions appear here, holding its first
        # sample until then.
        self.replay_delay = p['replay_start_delay']
        self._replay_matched: float | None = None
        self._replay_started = device != 'replay'
        self.create_timer(1.0 / rate, self.guard.wrap('device timer', self._tick))
        self.get_logger().info(f'vive: {device} device at {rate:g} Hz')

    def _waiting_for_teleop(self) -> bool:
        if self._replay_started:
            return False
        now = self.get_clock().now().nanoseconds * 1e-9
        if self._replay_matched is None:
            if self.joy_pub.get_subscription_count() and self.pose_pub.get_subscription_count():
                self._replay_matched = now
            return True
        if now - self._replay_matched < self.replay_delay:
            return True
        self.device.restart()
        self._replay_started = True
        self.get_logger().info('replay started (teleop subscribed)')
        return False

    def _tick(self) -> None:
        if self._waiting_for_teleop():
            self.device.restart()  # hold the first sample
        # At most one haptic pulse per tick, however many /vive/haptic messages came.
        if self._pending_pulse > 0:
            self.device.pulse(MAX_PULSE_S * self._pending_pulse)
            self._pending_pulse = 0.0
        s = self.device.read()
        stamp = self.get_clock().now().to_msg()
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, self.frame_id
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, s.pose[:3, 3])
        R = s.pose[:3, :3]
        q = Rotation.from_matrix(R).as_quat() if np.all(np.isfinite(R)) else [np.nan] * 4
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = map(float, q)
        joy = Joy(
            axes=[float(s.trigger)],
            buttons=[
                int(s.grip),
                int(s.keyframe_button),
                int(s.episode_button),
                int(s.valid),
                int(s.connected),
            ],
        )
        joy.header = pose.header
        self.joy_pub.publish(joy)
        self.pose_pub.publish(pose)

    def shutdown(self) -> None:
        """Close the device (run_node calls this after the spin)."""
        self.device.close()

    def _on_haptic(self, msg: JoyFeedbackArray) -> None:
        rumble = [f.intensity for f in msg.array if f.type == JoyFeedback.TYPE_RUMBLE]
        bad = [x for x in rumble if not math.isfinite(x) or not 0.0 <= x <= 1.0]
        if bad or len(rumble) != len(msg.array):
            kind = 'intensity' if bad else 'type'
            text = (
                f'intensity {bad[0]} is not in 0..1'
                if bad
                else f'{len(msg.array) - len(rumble)} entries are not TYPE_RUMBLE '
                f'({JoyFeedback.TYPE_RUMBLE})'
            )
            self.log.log(kind, f'/vive/haptic refused: {text}; no pulse')
            return
        self._pending_pulse = max(self._pending_pulse, max(rumble, default=0.0))


def main(args=None) -> int:
    """Entry point of `ros2 run vive_teleop vive`; exits 1 when it cannot start.

    It cannot start with a bad parameter, no replay file or no OpenVR controller.
    """
    return run_node(ViveNode, 'vive', args)
