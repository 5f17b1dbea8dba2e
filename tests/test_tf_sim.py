"""System test: `sim` + `state_publisher` as separate processes, /tf and /tf_static over DDS.

The chain link_base -> ... -> link_tcp is composed here from the /tf and /tf_static messages
(no tf2 in the pip set-up) and compared with xarm_motion's FK of the /joint_states of the same
stamp and with the sim's ground truth /sim/tcp_pose (1 mm); link_base -> camera_link ->
camera_color_frame -> camera_color_optical_frame with the calibration file (1 mm, 0.1 deg).
Bad input to state_publisher gets one throttled error line each, and the node goes on.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_perception.calibration import load_camera_extrinsics, save_camera_extrinsics

from support import read_log, wait_for

ARM = ['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6']
HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])  # the sim's home joints
TARGET = HOME + np.array([0.4, 0.2, -0.3, 0.5, -0.2, 0.7])
MOVING_LINKS = {
    'link1',
    'link2',
    'link3',
    'link4',
    'link5',
    'link6',
    'left_outer_knuckle',
    'left_finger',
    'left_inner_knuckle',
    'right_outer_knuckle',
    'right_finger',
    'right_inner_knuckle',
}
CAMERA_CHAIN = ['camera_link', 'camera_color_frame', 'camera_color_optical_frame']


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def matrix(transform) -> np.ndarray:
    """4x4 of a geometry_msgs/Transform."""
    t, q = transform.translation, transform.rotation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def compose(edges: dict, parent: str, child: str) -> np.ndarray:
    """T_parent_child from {child: (parent, T_parent_child)}: walk up from child to parent."""
    T = np.eye(4)
    frame = child
    while frame != parent:
        assert frame in edges, f'no transform to {frame} (chain {parent} -> {child})'
        up, T_up = edges[frame]
        T = T_up @ T
        frame = up
    return T


def pose_error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error deg) between two 4x4 poses."""
    dR = Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(np.degrees(dR))


class TfProbe:
    """Records /tf, /tf_static, /robot_description, /joint_states and /sim/tcp_pose."""

    def __init__(self, node) -> None:
        from geometry_msgs.msg import PoseStamped

        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.tf: list[TFMessage] = []
        self.static: list[TFMessage] = []
        self.description: str | None = None
        self.joints: dict[int, dict[str, float]] = {}
        self.tcp: dict[int, np.ndarray] = {}
        node.create_subscription(TFMessage, '/tf', self._on_tf, reliable)
        node.create_subscription(TFMessage, '/tf_static', self._on_static, latched)
        node.create_subscription(
            String, '/robot_description', lambda m: setattr(self, 'description', m.data), latched
        )
        node.create_subscription(JointState, '/joint_states', self._on_joints, reliable)
        node.create_subscription(PoseStamped, '/sim/tcp_pose', self._on_tcp, reliable)
        self.traj_pub = node.create_publisher(
            JointTrajectory,
            '/xarm6_traj_controller/joint_trajectory',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.joint_pub = node.create_publisher(
            JointState,
            '/joint_states',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )

    def _on_tf(self, msg: TFMessage) -> None:
        with self.lock:
            self.tf.append(msg)

    def _on_static(self, msg: TFMessage) -> None:
        with self.lock:
            self.static.append(msg)

    def _on_joints(self, msg: JointState) -> None:
        with self.lock:
            self.joints[stamp_ns(msg.header.stamp)] = dict(zip(msg.name, msg.position))

    def _on_tcp(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
        T[:3, 3] = [p.x, p.y, p.z]
        with self.lock:
            self.tcp[stamp_ns(msg.header.stamp)] = T

    def static_edges(self) -> dict:
        """{child: (parent, T)} of the last /tf_static message (it holds every static edge)."""
        with self.lock:
            msg = self.static[-1] if self.static else TFMessage()
        return {t.child_frame_id: (t.header.frame_id, matrix(t.transform)) for t in msg.transforms}


@pytest.fixture
def tf_graph(graph, probe, tmp_path):
    calibration = tmp_path / 'cam.yaml'
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [share_path('xarm_sim_bridge', 'config', 'sim.yaml')],
            {'camera_rate': 0.0, 'calibration_file': str(calibration)},
        ),
        NodeProcess(
            'xarm_sim_bridge', 'state_publisher', [], {'calibration_file': str(calibration)}
        ),
    )
    p = TfProbe(probe)
    yield p, calibration
    assert not g.failed(), f'a node died: {g.failed()}\n{read_log(tmp_path, "state_publisher")}'


def test_tf_chain_equals_fk_and_the_sim_and_the_camera_equals_its_calibration(tf_graph, tmp_path):
    from xarm_motion.kinematics import ArmKinematics

    p, calibration = tf_graph
    wait_for(
        lambda: (
            'camera_color_optical_frame' in p.static_edges()
            and len(p.tf) > 5
            and p.description is not None
        ),
        30.0,
        '/tf_static with the camera, /tf and /robot_description',
    )
    assert (
        p.description
        == share_path('xarm_sim_bridge', 'urdf', 'xarm6_with_gripper.urdf').read_text()
    )
    static = p.static_edges()
    assert set(static) == {'link_base', 'xarm_gripper_base_link', 'link_tcp', *CAMERA_CHAIN}
    assert static['link_base'][0] == 'world' and static['link_tcp'][0] == 'xarm_gripper_base_link'

    # The camera: link_base -> camera_link -> camera_color_frame -> camera_color_optical_frame.
    assert [static[f][0] for f in CAMERA_CHAIN] == ['link_base', *CAMERA_CHAIN[:2]]
    dpos, drot = pose_error(
        compose(static, 'link_base', 'camera_color_optical_frame'),
        load_camera_extrinsics(calibration),
    )
    assert dpos < 1e-3 and drot < 0.1, f'camera {dpos * 1000:.2f} mm, {drot:.3f} deg off'
    # realsense2_camera's convention: camera_link x forward = optical z.
    R_link_optical = compose(static, 'camera_link', 'camera_color_optical_frame')[:3, :3]
    np.testing.assert_allclose(R_link_optical @ [0, 0, 1], [1, 0, 0], atol=1e-9)

    # Move the arm: one point at t = 1 s, velocities zero at the end.
    wait_for(lambda: p.traj_pub.get_subscription_count() > 0, 10.0, 'the sim subscribing')
    point = JointTrajectoryPoint(positions=TARGET.tolist(), velocities=[0.0] * 6)
    point.time_from_start.sec = 1
    p.traj_pub.publish(JointTrajectory(joint_names=ARM, points=[point]))

    def moved() -> bool:
        with p.lock:
            latest = p.joints[max(p.joints)] if p.joints else {}
        return bool(latest) and np.max(np.abs(np.array([latest[j] for j in ARM]) - TARGET)) < 0.01

    wait_for(moved, 10.0, 'the arm at the target joints')
    time.sleep(0.3)

    kin = ArmKinematics()
    with p.lock:
        tf_messages = list(p.tf[-20:])
    tf_stamps = set()
    for msg in tf_messages:
        stamps = {stamp_ns(t.header.stamp) for t in msg.transforms}
        assert len(stamps) == 1, 'one /tf message carries one joint state stamp'
        tf_stamps |= stamps

    # Every /tf stamp is a joint-state stamp, but the probe need not hold all of them: the sim
    # sends /joint_states and /sim/tcp_pose at 100 Hz each, and on a loaded machine this
    # process's executor falls behind, so its KEEP_LAST readers drop samples (CI, 2 cores). Wait
    # for enough matches; a /tf stamped on its own clock would match none.
    def matched() -> set[int]:
        with p.lock:
            return tf_stamps & set(p.joints) & set(p.tcp)

    wait_for(
        lambda: len(matched()) >= 5,
        10.0,
        '/joint_states and /sim/tcp_pose with the stamps of 5 of the last 20 /tf messages '
        '(every /tf stamp must be a joint-state stamp)',
    )
    with p.lock:
        joints, tcp = dict(p.joints), dict(p.tcp)
    checked = 0
    for msg in tf_messages:
        stamp = stamp_ns(msg.transforms[0].header.stamp)
        assert {t.child_frame_id for t in msg.transforms} == MOVING_LINKS
        edges = {
            **static,
            **{t.child_frame_id: (t.header.frame_id, matrix(t.transform)) for t in msg.transforms},
        }
        if stamp not in joints or stamp not in tcp:
            continue
        T_tf = compose(edges, 'link_base', 'link_tcp')
        q = [joints[stamp][j] for j in ARM]
        for name, T in (('xarm_motion FK', kin.fk(q)), ('/sim/tcp_pose', tcp[stamp])):
            dpos, drot = pose_error(T_tf, T)
            assert dpos < 1e-3, f'/tf link_tcp {dpos * 1000:.2f} mm from {name}'
            assert drot < 0.1, f'/tf link_tcp {drot:.3f} deg from {name}'
        checked += 1
    assert checked >= 5, f'only {checked} /tf messages had a matching joint state and tcp pose'
    T_final = compose(edges, 'link_base', 'link_tcp')
    assert np.linalg.norm(T_final[:3, 3] - kin.fk(HOME)[:3, 3]) > 0.05, 'the TCP did not move'
    # At most publish_frequency (20 Hz) per joint of the sim's 100 Hz joint states.
    gaps = np.diff(sorted({stamp_ns(m.transforms[0].header.stamp) for m in tf_messages}))
    assert np.all(gaps >= 49_000_000), f'/tf faster than 20 Hz: gaps {gaps / 1e6} ms'


def test_bad_input_gets_a_throttled_error_and_the_node_keeps_running(graph, probe, tmp_path):
    calibration = tmp_path / 'later' / 'cam.yaml'  # does not exist yet
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'state_publisher',
            [],
            {
                'calibration_file': str(calibration),
                'calibration_check_period': 0.2,
                'log_throttle': 60.0,
                'ignore_timestamp': True,
            },
        )
    )
    p = TfProbe(probe)
    log = lambda: read_log(tmp_path, 'state_publisher')  # noqa: E731
    wait_for(lambda: 'does not exist' in log(), 20.0, 'the missing calibration reported')
    wait_for(
        lambda: p.joint_pub.get_subscription_count() > 0 and p.static,
        10.0,
        'state_publisher subscribing to /joint_states, its /tf_static',
    )
    assert 'camera_link' not in p.static_edges()
    for _ in range(10):
        p.joint_pub.publish(JointState(name=ARM, position=[0.0, float('nan'), 0, 0, 0, 0]))
        p.joint_pub.publish(JointState(name=ARM, position=[0.0] * 5))
        time.sleep(0.02)
    wait_for(
        lambda: 'non-finite position' in log() and 'name has 6 entries but position has 5' in log(),
        10.0,
        'both refusals logged',
    )
    time.sleep(0.5)
    assert log().count('non-finite position') == 1, log()  # 10 messages, one line (throttled)
    assert log().count('name has 6 entries') == 1, log()
    assert log().count('does not exist') == 1, log()  # checked every 0.2 s, throttled
    assert not p.tf, 'a refused joint state was published'

    # The node is still running: a good state and a written calibration go through.
    p.joint_pub.publish(JointState(name=ARM, position=TARGET.tolist()))
    wait_for(lambda: bool(p.tf), 10.0, '/tf after a good joint state')
    assert {t.child_frame_id for t in p.tf[-1].transforms} == {f'link{i}' for i in range(1, 7)}
    calibration.parent.mkdir()
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('xyz', [-120, 5, 80], degrees=True).as_matrix()
    T[:3, 3] = [1.0, 0.2, 0.6]
    save_camera_extrinsics(calibration, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat())
    wait_for(
        lambda: 'camera_color_optical_frame' in p.static_edges(),
        10.0,
        'the camera frames once the file exists',
    )
    static = p.static_edges()
    assert 'link_tcp' in static, "the robot's static frames went missing from /tf_static"
    dpos, drot = pose_error(compose(static, 'link_base', 'camera_color_optical_frame'), T)
    assert dpos < 1e-3 and drot < 0.1
    assert not g.failed()


def test_on_the_robot_only_the_camera_edge_comes_from_state_publisher(graph, probe, tmp_path):
    """On the robot only the camera edge comes from state_publisher.

    publish_robot:=false, camera_optical_frames:=false (robot.launch.py): xarm_description's
    robot_state_publisher and realsense2_camera own every other frame, so this node must publish
    link_base -> camera_link alone: no /tf, no /robot_description.
    """
    calibration = tmp_path / 'cam.yaml'
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('xyz', [-110, 3, 85], degrees=True).as_matrix()
    T[:3, 3] = [0.9, -0.1, 0.5]
    save_camera_extrinsics(calibration, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat())
    link_color = [0.0, 0.015, 0.0, 0.0, 0.0, 0.0, 1.0]  # a D435's colour frame in camera_link
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'state_publisher',
            [],
            {
                'calibration_file': str(calibration),
                'publish_robot': False,
                'camera_optical_frames': False,
                'camera_link_to_color': link_color,
            },
        )
    )
    p = TfProbe(probe)
    # The calibration is read by a timer: under load /tf_static comes a moment after start-up
    # (never empty: the node publishes it once it has an edge).
    wait_for(lambda: bool(p.static_edges()), 20.0, 'a /tf_static edge')
    assert all(m.transforms for m in p.static), 'an empty /tf_static was published'
    edges = p.static_edges()
    assert set(edges) == {'camera_link'}, f'expected only link_base -> camera_link: {edges}'
    assert edges['camera_link'][0] == 'link_base'
    # With the driver's camera_link -> colour optical chain, the calibration is reproduced.
    T_link_optical = np.eye(4)  # realsense2_camera's colour -> optical rotation, quaternion_optical
    T_link_optical[:3, :3] = Rotation.from_quat([-0.5, 0.5, -0.5, 0.5]).as_matrix()
    T_link_optical[:3, 3] = link_color[:3]
    dpos, drot = pose_error(edges['camera_link'][1] @ T_link_optical, T)
    assert dpos < 1e-3 and drot < 0.1, (dpos, drot)
    p.joint_pub.publish(JointState(name=ARM, position=TARGET.tolist()))
    time.sleep(1.0)
    assert not p.tf and p.description is None, (
        'the robot was published beside robot_state_publisher'
    )
    assert probe.count_publishers('/robot_description') == 0
    assert not g.failed()
