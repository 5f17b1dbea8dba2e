"""Untrusted input to `teleop` and `vive` (vive_teleop).

/joint_states, controller joy and pose, haptic feedback.

One teleop (the probe is the controller and the arm) and one vive (replay device, its outputs
remapped away from teleop) serve the module. After each bad input the node must be alive,
refuse it with the reason in its log, publish no target from it, and work again with good input.
Run: . scripts/env.sh && python -m pytest -q tests/test_untrusted_inputs_teleop.py
"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, Joy, JoyFeedback, JoyFeedbackArray

from gnfactor_bringup.process_graph import NodeProcess, share_path
from vive_teleop.controller_device import save_replay
from vive_teleop.teleop_mapping import ControllerSample

from support import wait_for
from untrusted_support import ModuleGraph, ModuleProbe

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
ARM = [f'joint{i}' for i in range(1, 7)]
Q0 = [0.0, -0.3, -0.6, 0.0, 0.9, 0.0]  # a pose with the TCP well inside the workspace
WS_MIN, WS_MAX = np.array([0.05, -0.6, 0.0]), np.array([0.9, 0.6, 0.8])
GOOD_JOY = ([0.0], [1, 0, 0, 1, 1])  # trigger; grip, keyframe, episode, pose_valid, connected
VIVE_POSE = '/untrusted/vive/pose'


class Controller:
    """The probe as the VIVE controller and the arm; keeps teleop's servo targets."""

    def __init__(self, node) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.targets: list[PoseStamped] = []
        self.vive_poses = 0
        self.joint_pub = node.create_publisher(JointState, '/joint_states', RELIABLE)
        self.joy_pub = node.create_publisher(
            Joy,
            '/vive/controller/joy',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.pose_pub = node.create_publisher(PoseStamped, '/vive/controller/pose', RELIABLE)
        self.haptic_pub = node.create_publisher(JoyFeedbackArray, '/vive/haptic', RELIABLE)
        node.create_subscription(PoseStamped, '/gnfactor/servo/target', self._on_target, RELIABLE)
        node.create_subscription(PoseStamped, VIVE_POSE, self._on_vive, RELIABLE)
        self.markers = 0

    def _on_target(self, msg: PoseStamped) -> None:
        with self.lock:
            self.targets.append(msg)

    def _on_vive(self, msg: PoseStamped) -> None:
        with self.lock:
            self.vive_poses += 1

    def joints(self, names=ARM, positions=Q0) -> None:
        self.joint_pub.publish(JointState(name=list(names), position=[float(v) for v in positions]))

    def joy(self, axes=GOOD_JOY[0], buttons=GOOD_JOY[1]) -> None:
        self.joy_pub.publish(Joy(axes=[float(a) for a in axes], buttons=[int(b) for b in buttons]))

    def pose(
        self, sec: int, position=(0.1, 1.1, 0.3), quat=(0.0, 0.0, 0.0, 1.0), frame='vive_standing'
    ) -> None:
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.frame_id = sec, frame
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(v) for v in position)
        q.x, q.y, q.z, q.w = (float(v) for v in quat)
        self.pose_pub.publish(msg)

    def targets_in(self, lo: int, hi: int) -> list[PoseStamped]:
        with self.lock:
            return [t for t in self.targets if lo <= t.header.stamp.sec < hi]


@pytest.fixture(scope='module')
def env(tmp_path_factory):
    base = tmp_path_factory.mktemp('untrusted_teleop')
    replay = base / 'hand.csv'
    save_replay(replay, [ControllerSample(t, np.eye(4)) for t in (0.0, 1.0)])
    teleop_yaml = share_path('vive_teleop', 'config', 'teleop.yaml')
    graph = ModuleGraph(base)
    probe = ModuleProbe('untrusted_teleop_probe')
    c = Controller(probe.node)
    graph.start(
        NodeProcess(
            'vive_teleop', 'teleop', [teleop_yaml], {'control_recorder': False, 'log_throttle': 0.0}
        ),
        NodeProcess(
            'vive_teleop',
            'vive',
            [teleop_yaml],
            {'device': 'replay', 'replay_file': str(replay), 'loop': True, 'log_throttle': 0.0},
            arguments=[
                '--ros-args',
                '-r',
                f'/vive/controller/pose:={VIVE_POSE}',
                '-r',
                '/vive/controller/joy:=/untrusted/vive/joy',
            ],
        ),
    )
    wait_for(
        lambda: (
            c.pose_pub.get_subscription_count()
            and c.joy_pub.get_subscription_count()
            and c.joint_pub.get_subscription_count()
            and probe.node.count_publishers('/gnfactor/servo/target')
        ),
        30.0,
        'teleop and the probe to discover each other',
    )
    wait_for(
        lambda: c.haptic_pub.get_subscription_count() >= 1 and c.vive_poses > 0,
        30.0,
        'vive running',
    )
    yield SimpleNamespace(graph=graph, c=c)
    graph.stop()
    probe.close()


def sync(env) -> None:
    """Wait until teleop has handled every pose sent so far.

    A marker pose in a unique frame is refused with its name in the log (poses are handled in
    order).
    """
    env.c.markers += 1
    name = f'marker_{env.c.markers}'
    env.c.pose(0, frame=name)
    env.graph.wait_log('teleop', f"frame_id '{name}' is not 'vive_standing'")


def assert_targets_sane(env) -> None:
    with env.c.lock:
        targets = list(env.c.targets)
    for t in targets:
        p, q = t.pose.position, t.pose.orientation
        xyz, quat = np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])
        assert (
            t.header.frame_id == 'link_base'
            and np.all(np.isfinite(xyz))
            and np.all(np.isfinite(quat))
        )
        assert np.all(xyz >= WS_MIN - 1e-9) and np.all(xyz <= WS_MAX + 1e-9), xyz
        assert abs(np.linalg.norm(quat) - 1.0) < 1e-6
    assert env.graph.alive('teleop'), env.graph.log('teleop')[-3000:]


def tcp_position() -> np.ndarray:
    from xarm_motion.kinematics import ArmKinematics

    return ArmKinematics(None, ARM).fk(Q0)[:3, 3]


def test_bad_joint_states_never_anchor_the_target(env):
    c = env.c
    bad = [
        (ARM, Q0[:5] + [float('nan')], 'joint6 position is nan'),
        (ARM, Q0[:3], 'name has 6 entries but position has 3'),
        (ARM + ['joint1'], Q0 + [0.0], 'joint1 is named twice'),
    ]
    for names, positions, reason in bad:
        c.joints(names, positions)
        env.graph.wait_log(
            'teleop', f'/joint_states refused: {reason}; not used for the TCP anchor'
        )
    for i in range(300):  # unknown joints only: nothing kept, nothing anchored
        c.joints([f'other_{i}'], [0.0])
    c.joy()
    for k in range(5):
        c.pose(100 + k)
    sync(env)
    assert not c.targets_in(100, 200), 'a target from refused /joint_states'
    assert 'no /joint_states yet: holding' in env.graph.log('teleop')
    c.joints()
    c.joy()
    wait_for(
        lambda: (c.pose(200) or True) and c.targets_in(200, 300),
        20.0,
        'a target once /joint_states is good',
    )
    first = c.targets_in(200, 300)[0].pose.position
    np.testing.assert_allclose(
        [first.x, first.y, first.z], tcp_position(), atol=1e-6
    )  # anchored at the TCP
    assert_targets_sane(env)


def test_bad_joy_holds_until_a_good_one(env):
    c = env.c
    c.joints()
    bad = [
        ([float('nan')], GOOD_JOY[1], 'axes hold a NaN or infinite value'),
        ([1.5], GOOD_JOY[1], 'trigger axis 1.5 is outside 0..1'),
        ([0.0], [1, 2, 0, 1, 1], 'buttons must be 0 or 1, got [2]'),
        ([0.0], [1, 0, 0], '3 buttons, expected 5'),
        ([], GOOD_JOY[1], 'axes is empty'),
    ]
    for axes, buttons, reason in bad:
        c.joy(axes, buttons)
        env.graph.wait_log('teleop', f'/vive/controller/joy refused: {reason}')
    for k in range(5):
        c.pose(1000 + k)
    sync(env)
    assert not c.targets_in(1000, 2000), 'a target while the latest joy was refused'
    c.joy()
    wait_for(
        lambda: (c.pose(2000, position=(0.15, 1.1, 0.3)) or True) and c.targets_in(2000, 3000),
        20.0,
        'a target after a good joy',
    )
    first = c.targets_in(2000, 3000)[0].pose.position  # re-anchored: no jump to the moved hand
    np.testing.assert_allclose([first.x, first.y, first.z], tcp_position(), atol=1e-6)
    assert_targets_sane(env)


def test_bad_controller_poses_hold_and_re_anchor(env):
    c = env.c
    c.joints()
    c.joy()
    bad = [
        (dict(position=(float('nan'), 1.1, 0.3)), 'pose has a NaN or infinite value'),
        (dict(quat=(0.0, 0.0, 0.0, 5.0)), 'orientation quaternion has norm 5, not within 1 +- 0.1'),
        (dict(quat=(0.0, 0.0, 0.0, 0.0)), 'orientation quaternion has norm 0'),
        (dict(frame='camera_link'), "frame_id 'camera_link' is not 'vive_standing'"),
    ]
    for k, (kwargs, reason) in enumerate(bad):
        c.pose(3000 + k, **kwargs)
        env.graph.wait_log('teleop', f'/vive/controller/pose refused: {reason}')
    assert (
        'value: position [nan, 1.1, 0.3], orientation [0.0, 0.0, 0.0, 1.0]; holding'
        in env.graph.log('teleop')
    )
    sync(env)
    assert not c.targets_in(3000, 4000), 'a target from a refused pose'
    wait_for(
        lambda: (c.pose(4000, position=(0.4, 1.1, 0.3)) or True) and c.targets_in(4000, 5000),
        20.0,
        'a target from a good pose 30 cm away',
    )
    first = c.targets_in(4000, 5000)[0].pose.position
    np.testing.assert_allclose(
        [first.x, first.y, first.z], tcp_position(), atol=1e-6
    )  # nothing jumped
    assert_targets_sane(env)


def test_vive_refuses_bad_haptic_feedback_and_survives_a_flood(env):
    c = env.c

    def feedback(*entries):
        return JoyFeedbackArray(
            array=[JoyFeedback(type=t, id=0, intensity=float(i)) for t, i in entries]
        )

    rumble, led = JoyFeedback.TYPE_RUMBLE, JoyFeedback.TYPE_LED
    for msg, reason in [
        (feedback((rumble, float('nan'))), 'intensity nan is not in 0..1'),
        (feedback((rumble, 5.0)), 'intensity 5.0 is not in 0..1'),
        (feedback((rumble, 0.5), (led, 1.0)), '1 entries are not TYPE_RUMBLE (1)'),
    ]:
        c.haptic_pub.publish(msg)
        env.graph.wait_log('vive', f'/vive/haptic refused: {reason}; no pulse')
    for _ in range(2000):
        c.haptic_pub.publish(feedback((rumble, 1.0)))
    with c.lock:
        before = c.vive_poses
    wait_for(
        lambda: c.vive_poses > before + 90,
        20.0,
        'vive still publishing at its rate after the flood',
    )
    assert env.graph.alive('vive') and 'Traceback' not in env.graph.log('vive')
    assert 'Traceback' not in env.graph.log('teleop')


def test_vive_refuses_a_bad_rate_at_start_up(env):
    teleop_yaml = share_path('vive_teleop', 'config', 'teleop.yaml')
    g = env.graph.start(
        NodeProcess(
            'vive_teleop',
            'vive',
            [teleop_yaml],
            {'device': 'replay', 'replay_file': str(env.graph.base / 'hand.csv'), 'rate': 0.0},
            name='vive_rate_0',
        )
    )
    wait_for(lambda: g.failed(), 30.0, 'vive with rate 0 to exit')
    assert g.failed() == {'vive_rate_0': 1}
    assert 'cannot start: parameter rate = 0.0 Hz is out of range [1, 1000]' in env.graph.log(
        'vive_rate_0'
    )
