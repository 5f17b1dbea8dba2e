"""System test: `sim` and `trajectory` as separate processes, keyframes over DDS.

Checks the contract of docs/interfaces.md: reached keyframes (5 mm, 2 deg) with SUCCEEDED,
refusals with ABORTED and no motion, estop stopping the arm within 100 ms.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from gnfactor_bringup.process_graph import NodeProcess, share_path

from support import read_log, wait_for

DOWN = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))  # tool z pointing at the table
ROGUE = 'rogue'  # frame_id of the joint states a test publishes against the motion node


def is_hold(msg: JointTrajectory) -> bool:
    """Return True for the motion nodes' stop: one point, at time_from_start 0, zero velocities."""
    return (
        len(msg.points) == 1
        and msg.points[0].time_from_start.sec == 0
        and msg.points[0].time_from_start.nanosec == 0
        and not any(msg.points[0].velocities)
    )


class Probe:
    """Publishes keyframes and records joint states, TCP poses and statuses."""

    def __init__(self, node) -> None:
        self.node = node
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.pose_pub = node.create_publisher(PoseStamped, '/gnfactor/keyframe/pose', reliable)
        self.grip_pub = node.create_publisher(JointState, '/gnfactor/keyframe/gripper', reliable)
        self.estop_pub = node.create_publisher(Bool, '/gnfactor/estop', latched)
        self.lock = threading.Lock()
        # (header stamp, s; positions; velocities): the sim's stamps are its wall clock
        self.joints: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.tcp: PoseStamped | None = None
        self.statuses: dict[tuple[int, int], list[int]] = {}
        # 5 s of 100 Hz states: the middleware's thread queues them while this process's
        # executor is starved, so a loaded machine delays samples here but does not drop them
        # (a depth-10 queue lost every state older than 100 ms, the estop's rest state among
        # them, and the first rest state seen came late).
        history = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(JointState, '/joint_states', self._on_joints, history)
        node.create_subscription(PoseStamped, '/sim/tcp_pose', self._on_tcp, reliable)
        node.create_subscription(GoalStatus, '/gnfactor/keyframe/status', self._on_status, reliable)
        # Receive times (wall s) of the motion node's hold trajectories (one point at
        # time_from_start 0): they split an estop's latency into the motion node's part and the
        # sim's.
        self.holds: list[float] = []
        node.create_subscription(
            JointTrajectory,
            '/xarm6_traj_controller/joint_trajectory',
            self._on_arm_trajectory,
            reliable,
        )
        self._stamp = 1

    def _on_joints(self, msg: JointState) -> None:
        if msg.header.frame_id == ROGUE:  # a test's own bad publisher, not the robot
            return
        with self.lock:
            self.joints.append(
                (
                    msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                    np.array(msg.position[:6]),
                    np.array(msg.velocity[:6]),
                )
            )

    def _on_arm_trajectory(self, msg: JointTrajectory) -> None:
        if is_hold(msg):
            with self.lock:
                self.holds.append(time.time())

    def _on_tcp(self, msg: PoseStamped) -> None:
        self.tcp = msg

    def _on_status(self, msg: GoalStatus) -> None:
        key = (msg.goal_info.stamp.sec, msg.goal_info.stamp.nanosec)
        with self.lock:
            self.statuses.setdefault(key, []).append(msg.status)

    def send(
        self,
        position,
        rotation: Rotation = DOWN,
        gripper_open=1.0,
        ignore_collisions=1.0,
        frame_id='link_base',
        quaternion=None,
    ) -> tuple[int, int]:
        """Publish one keyframe (pose + gripper, same stamp); return its stamp key."""
        self._stamp += 1
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp.sec, pose.header.stamp.nanosec = 1000 + self._stamp, 0
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, position)
        q = rotation.as_quat() if quaternion is None else quaternion
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = map(float, q)
        grip = JointState(
            name=['gripper_open', 'ignore_collisions'],
            position=[float(gripper_open), float(ignore_collisions)],
        )
        grip.header.stamp = pose.header.stamp
        self.grip_pub.publish(grip)
        self.pose_pub.publish(pose)
        self.last_sent = (grip, pose)
        return (pose.header.stamp.sec, 0)

    def repeat(self) -> None:
        """Publish the last keyframe again, same stamp (what a sender does without a status)."""
        grip, pose = self.last_sent
        self.grip_pub.publish(grip)
        self.pose_pub.publish(pose)

    def final_status(self, key, timeout: float) -> int:
        wait_for(
            lambda: any(
                s in (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED)
                for s in self.statuses.get(key, [])
            ),
            timeout,
            f'a final status for keyframe {key}',
        )
        return self.statuses[key][-1]

    def last_joints(self) -> np.ndarray:
        with self.lock:
            return self.joints[-1][1].copy()


@pytest.fixture
def robot(graph, probe, tmp_path):
    sim_yaml = share_path('xarm_sim_bridge', 'config', 'sim.yaml')
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [sim_yaml],
            {'camera_rate': 0.0, 'calibration_file': str(tmp_path / 'cam.yaml')},
        ),
        NodeProcess('xarm_motion', 'trajectory', [motion_yaml]),
    )
    p = Probe(probe)
    wait_for(lambda: p.tcp is not None and len(p.joints) > 10, 20.0, 'sim joint states')
    # The motion node is up once it has matched our keyframe publishers.
    wait_for(
        lambda: p.pose_pub.get_subscription_count() > 0 and p.grip_pub.get_subscription_count() > 0,
        20.0,
        'trajectory subscriptions',
    )
    time.sleep(0.5)
    yield p
    assert not g.failed(), f'a node died: {g.failed()}\n{read_log(tmp_path, "trajectory")}'


def _tcp_error(tcp: PoseStamped, position, rotation: Rotation) -> tuple[float, float]:
    p = tcp.pose.position
    o = tcp.pose.orientation
    dpos = np.linalg.norm(np.array([p.x, p.y, p.z]) - np.asarray(position))
    drot = (Rotation.from_quat([o.x, o.y, o.z, o.w]) * rotation.inv()).magnitude()
    return float(dpos), float(np.degrees(drot))


def test_keyframes_reached_with_succeeded(robot, tmp_path):
    tilt = Rotation.from_euler('y', 20, degrees=True) * DOWN
    targets = [
        ((0.40, 0.10, 0.20), DOWN, 1.0, 1.0),
        ((0.45, -0.15, 0.12), tilt, 0.0, 0.0),  # with the approach pre-pose, closing
        ((0.30, 0.0, 0.30), DOWN, 1.0, 0.0),
    ]
    for position, rotation, grip, ignore in targets:
        key = robot.send(position, rotation, gripper_open=grip, ignore_collisions=ignore)
        status = robot.final_status(key, 15.0)
        assert status == GoalStatus.STATUS_SUCCEEDED, read_log(tmp_path, 'trajectory')
        time.sleep(0.1)
        dpos, drot = _tcp_error(robot.tcp, position, rotation)
        assert dpos < 0.005, f'TCP {dpos * 1000:.1f} mm from {position}'
        assert drot < 2.0, f'TCP {drot:.2f} deg from the target orientation'
        assert robot.statuses[key][0] == GoalStatus.STATUS_EXECUTING


def test_a_repeated_keyframe_runs_once_and_gets_its_status_again(robot, tmp_path):
    # A long motion (base turn and wrist turn), so that the repeat comes during it.
    key = robot.send((0.45, -0.3, 0.1), Rotation.from_euler('z', 90, degrees=True) * DOWN)
    wait_for(lambda: GoalStatus.STATUS_EXECUTING in robot.statuses.get(key, []), 5.0, 'EXECUTING')
    robot.repeat()  # during the motion: answered EXECUTING, the motion is not restarted
    wait_for(
        lambda: robot.statuses[key].count(GoalStatus.STATUS_EXECUTING) == 2,
        5.0,
        'EXECUTING again for the repeat',
    )
    assert robot.final_status(key, 15.0) == GoalStatus.STATUS_SUCCEEDED
    time.sleep(0.2)
    before = robot.last_joints()
    robot.repeat()  # after it: answered SUCCEEDED, nothing moves
    wait_for(lambda: len(robot.statuses[key]) == 4, 5.0, 'the final status again')
    assert (
        robot.statuses[key] == [GoalStatus.STATUS_EXECUTING] * 2 + [GoalStatus.STATUS_SUCCEEDED] * 2
    )
    time.sleep(0.5)
    assert np.max(np.abs(robot.last_joints() - before)) < 1e-3, 'a repeated keyframe moved the arm'
    log = read_log(tmp_path, 'trajectory')
    assert log.count(f'keyframe {key[0]}.000000000:') == 1, log  # planned and executed once
    assert log.count(f'keyframe {key[0]}.000000000 received again') == 2, log


@pytest.mark.parametrize(
    'kwargs, reason',
    [
        (dict(position=(0.88, 0.55, 0.75)), 'unreachable'),
        (dict(position=(1.5, 0.0, 0.2)), 'outside the workspace'),
        (dict(position=(0.4, float('nan'), 0.2)), 'non-finite'),
        (dict(position=(0.4, 0.0, 0.2), quaternion=(0.0, 0.0, 0.0, 0.0)), 'zero quaternion'),
        (dict(position=(0.4, 0.0, 0.2), frame_id='world'), "frame_id is 'world'"),
    ],
)
def test_refused_keyframes_abort_without_motion(robot, tmp_path, kwargs, reason):
    before = robot.last_joints()
    key = robot.send(**kwargs)
    assert robot.final_status(key, 10.0) == GoalStatus.STATUS_ABORTED
    time.sleep(0.5)
    assert np.max(np.abs(robot.last_joints() - before)) < 1e-3, 'the arm moved'
    wait_for(lambda: reason in read_log(tmp_path, 'trajectory'), 5.0, f'log line: {reason}')


def test_real_time_stamps_are_the_tick_schedule(robot):
    # Each /joint_states stamp is when that state was true: on the tick grid, a whole number of
    # control periods (10 ms) after the previous one, however late a loaded machine lets the
    # physics thread run a tick. (More than one period where this process's depth-10 queue
    # dropped samples it read too late; only a thread over 100 ms behind re-anchors the grid.)
    time.sleep(1.0)
    with robot.lock:
        stamps = np.array([t for t, _, _ in robot.joints[-90:]])
    ticks = np.diff(stamps) / 0.01
    assert len(ticks) > 50
    whole = np.round(ticks)
    on_grid = (np.abs(ticks - whole) < 2e-4) & (whole >= 1)
    assert np.all(on_grid | (ticks > 10)), f'stamp steps off the 10 ms grid: {ticks[~on_grid]}'
    assert np.median(ticks) == pytest.approx(1.0), 'most stamps are one tick apart'


def _speed_trace(robot: Probe, since: float, span: float) -> str:
    """Return the probe's joint states from `since` for `span` s (wall s): stamp and top speed.

    A failure then shows whether the arm was slow to stop (speeds falling late, or springing
    back) or the states were missing (gaps between stamps).
    """
    with robot.lock:
        rows = [
            (t, float(np.max(np.abs(v)))) for t, _, v in robot.joints if since < t <= since + span
        ]
    return ', '.join(f'{(t - since) * 1000:.0f}: {speed:.2f}' for t, speed in rows)


def test_estop_stops_the_arm_within_100ms(robot, tmp_path):
    key = robot.send((0.45, -0.3, 0.1), Rotation.from_euler('z', 90, degrees=True) * DOWN)
    wait_for(lambda: GoalStatus.STATUS_EXECUTING in robot.statuses.get(key, []), 5.0, 'EXECUTING')
    wait_for(lambda: np.max(np.abs(robot.joints[-1][2])) > 0.5, 5.0, 'the arm moving fast')
    # Measured on the sim's stamps (in real-time mode its tick schedule on the wall clock; a
    # command acts from the first tick after DDS received it): the bound covers the estop's
    # delivery, the motion node, the hold's delivery and the arm's deceleration, not the
    # delivery of joint states back to this process, which a loaded CI machine can delay.
    t_estop = time.time()
    robot.estop_pub.publish(Bool(data=True))
    assert robot.final_status(key, 2.0) == GoalStatus.STATUS_ABORTED

    def stopped_at() -> float | None:
        with robot.lock:
            for t, _, v in robot.joints:
                if t > t_estop and np.max(np.abs(v)) < 0.05:
                    return t
        return None

    wait_for(lambda: stopped_at() is not None, 2.0, 'the arm at rest after estop')
    latency = stopped_at() - t_estop
    with robot.lock:
        hold = next((t for t in robot.holds if t > t_estop), None)
    # The hold's receive time here is an upper bound on when the motion node sent it.
    where = (
        'no hold trajectory seen here'
        if hold is None
        else f'the hold trajectory reached this process {(hold - t_estop) * 1000:.0f} ms after '
        f'the estop'
    )
    assert latency < 0.1, (
        f'arm stopped {latency * 1000:.0f} ms after estop ({where}); the states after the estop '
        f'(ms after it: fastest joint, rad/s): {_speed_trace(robot, t_estop, latency)}'
    )
    held = robot.last_joints()
    # While estop is on, keyframes are refused and nothing moves.
    key2 = robot.send((0.3, 0.0, 0.3))
    assert robot.final_status(key2, 5.0) == GoalStatus.STATUS_ABORTED
    time.sleep(0.3)
    assert np.max(np.abs(robot.last_joints() - held)) < 2e-3
    robot.estop_pub.publish(Bool(data=False))
    wait_for(lambda: 'estop released' in read_log(tmp_path, 'trajectory'), 5.0, 'release')
    key3 = robot.send((0.3, 0.0, 0.3))
    assert robot.final_status(key3, 15.0) == GoalStatus.STATUS_SUCCEEDED


def test_estop_during_planning_wins(graph, probe, tmp_path):
    # Planning made slow (3 s): the estop is handled at once, in its own executor thread, and
    # the keyframe being planned is never sent to the controller. The estop goes out 1 s after
    # the keyframe, so it lands inside the planning even when a loaded machine delivers the
    # keyframe a second late (at 0.5 s after a 1.5 s delay, one loaded run's keyframe arrived
    # after the estop and was refused as 'estop is active': safe, but not this test's case).
    sim_yaml = share_path('xarm_sim_bridge', 'config', 'sim.yaml')
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [sim_yaml],
            {'camera_rate': 0.0, 'calibration_file': str(tmp_path / 'cam.yaml')},
        ),
        NodeProcess('xarm_motion', 'trajectory', [motion_yaml], {'debug_planning_delay': 3.0}),
    )
    robot = Probe(probe)
    arm_msgs: list[tuple[float, bool]] = []  # (receive time, is a hold) of each arm trajectory
    probe.create_subscription(
        JointTrajectory,
        '/xarm6_traj_controller/joint_trajectory',
        lambda m: arm_msgs.append((time.time(), is_hold(m))),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    wait_for(
        lambda: (
            len(robot.joints) > 10
            and robot.pose_pub.get_subscription_count() > 0
            and robot.grip_pub.get_subscription_count() > 0
        ),
        20.0,
        'sim joint states and trajectory',
    )
    time.sleep(0.5)
    before = robot.last_joints()
    key = robot.send((0.35, 0.05, 0.25))
    time.sleep(1.0)  # inside the 3 s planning
    t_estop = time.time()
    robot.estop_pub.publish(Bool(data=True))
    wait_for(lambda: any(t > t_estop and h for t, h in arm_msgs), 2.0, 'the hold trajectory')
    hold = next(t for t, h in arm_msgs if t > t_estop and h)
    assert hold - t_estop < 0.5, f'the hold came {(hold - t_estop) * 1000:.0f} ms after the estop'
    assert robot.final_status(key, 8.0) == GoalStatus.STATUS_ABORTED
    time.sleep(0.5)
    assert all(h for _, h in arm_msgs), 'the keyframe planned during the estop was sent'
    assert np.max(np.abs(robot.last_joints() - before)) < 1e-3, 'the arm moved'
    # The status goes out before the log line: a descheduled node writes it a little later.
    wait_for(
        lambda: 'estop pressed while it was being planned' in read_log(tmp_path, 'trajectory'),
        5.0,
        "trajectory's log of the keyframe refused after its planning",
    )
    assert not g.failed()


def _motion_node_alone(graph, probe, **parameters) -> Probe:
    """Start `trajectory` with no robot (no /joint_states); return a probe it has matched."""
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    graph(NodeProcess('xarm_motion', 'trajectory', [motion_yaml], parameters))
    p = Probe(probe)
    wait_for(
        lambda: p.pose_pub.get_subscription_count() > 0 and p.grip_pub.get_subscription_count() > 0,
        20.0,
        'trajectory subscriptions',
    )
    time.sleep(0.3)
    return p


def test_no_motion_without_fresh_joint_states(graph, probe, tmp_path):
    # No robot state ever: the keyframe waits first_state_wait (here 2 s), then is refused.
    p = _motion_node_alone(graph, probe, first_state_wait=2.0)
    t0 = time.monotonic()
    key = p.send((0.3, 0.0, 0.3))
    assert p.final_status(key, 8.0) == GoalStatus.STATUS_ABORTED
    assert time.monotonic() - t0 > 1.9, 'refused before first_state_wait'
    wait_for(lambda: 'no /joint_states yet' in read_log(tmp_path, 'trajectory'), 5.0, 'reason')


def _long_motion(robot) -> tuple[int, int]:
    """Start a keyframe with a long joint motion (base and wrist turn); return its key."""
    key = robot.send((0.45, -0.3, 0.1), Rotation.from_euler('z', 90, degrees=True) * DOWN)
    wait_for(lambda: GoalStatus.STATUS_EXECUTING in robot.statuses.get(key, []), 5.0, 'EXECUTING')
    wait_for(lambda: np.max(np.abs(robot.joints[-1][2])) > 0.5, 5.0, 'the arm moving fast')
    return key


def test_an_empty_trajectory_does_not_stop_the_arm_as_on_jazzy(robot, probe, tmp_path):
    # ROS 1's JTC stopped on an empty message; Jazzy's drops it ("Empty trajectory received")
    # and the arm goes on: the old estop would have done nothing on the real xArm.
    arm_pub = probe.create_publisher(
        JointTrajectory,
        '/xarm6_traj_controller/joint_trajectory',
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    wait_for(lambda: arm_pub.get_subscription_count() > 0, 10.0, 'the sim subscribing')
    key = _long_motion(robot)
    arm_pub.publish(JointTrajectory(joint_names=[f'joint{i}' for i in range(1, 7)]))
    wait_for(
        lambda: 'Empty trajectory received' in read_log(tmp_path, 'sim'),
        5.0,
        'the sim refusing the empty trajectory',
    )
    with robot.lock:
        moving = [t for t, _, v in robot.joints if np.max(np.abs(v)) > 0.3]
    assert robot.final_status(key, 15.0) == GoalStatus.STATUS_SUCCEEDED
    with robot.lock:
        assert (
            any(t > moving[-1] for t, _, v in robot.joints if np.max(np.abs(v)) > 0.3)
            or len(moving) > 20
        ), 'the arm stopped on the empty trajectory'


def test_the_sim_refuses_what_the_jazzy_controller_refuses(robot, probe, tmp_path):
    arm_pub = probe.create_publisher(
        JointTrajectory,
        '/xarm6_traj_controller/joint_trajectory',
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    wait_for(lambda: arm_pub.get_subscription_count() > 0, 10.0, 'the sim subscribing')
    names = [f'joint{i}' for i in range(1, 7)]
    q0 = robot.last_joints()
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectoryPoint

    def message(
        positions, velocities=(), accelerations=(), effort=(), t=1.0, stamp=None, joint_names=names
    ) -> JointTrajectory:
        msg = JointTrajectory(
            joint_names=list(joint_names),
            points=[
                JointTrajectoryPoint(
                    positions=[float(x) for x in positions],
                    velocities=[float(x) for x in velocities],
                    accelerations=[float(x) for x in accelerations],
                    effort=[float(x) for x in effort],
                    time_from_start=Duration(sec=int(t), nanosec=int((t % 1) * 1e9)),
                )
            ],
        )
        if stamp is not None:
            msg.header.stamp = stamp
        return msg

    target = q0 + 0.3
    nan = [float('nan')] + [0.0] * 5
    past = probe.get_clock().now().to_msg()
    past.sec -= 30
    beyond = q0.copy()
    beyond[2] = 0.5  # joint3's upper limit is 0.19198 rad
    cases = [
        (message(target, velocities=nan), 'non-finite velocities'),
        (message(target, velocities=[0.0] * 6, accelerations=nan), 'non-finite accelerations'),
        (message(target, stamp=past), 'ends in the past'),
        (message(beyond), 'joint3 = 0.5000 rad is beyond its limits'),
        (message(target, effort=[1.0] * 6), 'effort fields'),
        (
            message(target, velocities=[0.2] * 6),
            'Velocity of last trajectory point of joint joint1 is not zero',
        ),
        (message(target[:5], joint_names=names[:5]), "don't match the controller joints"),
    ]
    for msg, reason in cases:
        arm_pub.publish(msg)
        wait_for(lambda: reason in read_log(tmp_path, 'sim'), 5.0, f'the sim refusing: {reason}')
    time.sleep(0.5)
    assert np.max(np.abs(robot.last_joints() - q0)) < 1e-3, 'a refused trajectory moved the arm'
    # The physics thread is alive: joint states keep coming, and a keyframe still works.
    n = len(robot.joints)
    wait_for(lambda: len(robot.joints) > n + 20, 5.0, 'joint states after the bad trajectories')
    key = robot.send((0.3, 0.0, 0.3))
    assert robot.final_status(key, 15.0) == GoalStatus.STATUS_SUCCEEDED


def test_rogue_joint_states_are_refused_and_block_motion(robot, probe, tmp_path):
    rogue = probe.create_publisher(
        JointState, '/joint_states', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    names = [f'joint{i}' for i in range(1, 7)]
    wait_for(lambda: rogue.get_subscription_count() > 0, 10.0, 'the motion node subscribing')
    q0 = robot.last_joints()

    # Non-finite states: refused, counted, and the node lives on.
    def state(**fields) -> JointState:
        msg = JointState(name=names, **fields)
        msg.header.frame_id = ROGUE
        return msg

    for _ in range(20):
        rogue.publish(state(position=[float('nan')] + q0[1:].tolist()))
        rogue.publish(state(position=q0.tolist(), velocity=[float('inf')] * 6))
        time.sleep(0.01)
    wait_for(
        lambda: 'non-finite position of joint1' in read_log(tmp_path, 'trajectory'),
        5.0,
        'the NaN state refused',
    )
    # A plausible but wrong state from a second publisher (joint1 = 1.5 rad, at 50 Hz):
    # refused as a jump, and no keyframe starts while the two disagree.
    stop = threading.Event()

    def publish_rogue() -> None:
        wrong = q0.copy()
        wrong[0] = 1.5
        while not stop.is_set():
            rogue.publish(state(position=wrong.tolist()))
            time.sleep(0.02)

    thread = threading.Thread(target=publish_rogue, daemon=True)
    thread.start()
    try:
        wait_for(
            lambda: 'joint1 moved' in read_log(tmp_path, 'trajectory'),
            5.0,
            'the wrong state refused',
        )
        key = robot.send((0.3, 0.1, 0.3))
        assert robot.final_status(key, 10.0) == GoalStatus.STATUS_ABORTED
        # The node's log is another process's stdout: the result can arrive before its line.
        wait_for(
            lambda: 'inconsistent' in read_log(tmp_path, 'trajectory'),
            5.0,
            'the keyframe refused as inconsistent',
        )
        time.sleep(0.3)
        assert np.max(np.abs(robot.last_joints() - q0)) < 1e-3, 'the arm moved'
    finally:
        stop.set()
        thread.join()
    # The rogue publisher stopped: after max_joint_state_age, motion works again.
    time.sleep(1.0)
    key = robot.send((0.3, 0.1, 0.3))
    assert robot.final_status(key, 15.0) == GoalStatus.STATUS_SUCCEEDED, read_log(
        tmp_path, 'trajectory'
    )


def _graph_with(graph, probe, tmp_path, **params) -> Probe:
    sim_yaml = share_path('xarm_sim_bridge', 'config', 'sim.yaml')
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [sim_yaml],
            {'camera_rate': 0.0, 'calibration_file': str(tmp_path / 'cam.yaml')},
        ),
        NodeProcess('xarm_motion', 'trajectory', [motion_yaml], params),
    )
    robot = Probe(probe)
    wait_for(
        lambda: (
            len(robot.joints) > 10
            and robot.pose_pub.get_subscription_count() > 0
            and robot.grip_pub.get_subscription_count() > 0
        ),
        20.0,
        'sim joint states and trajectory',
    )
    time.sleep(0.5)
    return robot


def test_dry_run_plans_and_shows_but_never_moves(graph, probe, tmp_path):
    from visualization_msgs.msg import MarkerArray

    robot = _graph_with(graph, probe, tmp_path, dry_run=True)
    paths: list[MarkerArray] = []
    probe.create_subscription(
        MarkerArray,
        '/gnfactor/motion/planned_path',
        paths.append,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    time.sleep(0.5)
    before = robot.last_joints()
    key = robot.send((0.35, 0.1, 0.2))
    assert robot.final_status(key, 10.0) == GoalStatus.STATUS_ABORTED
    wait_for(lambda: bool(paths), 5.0, 'the planned path markers')
    line = paths[-1].markers[0]
    end = np.array([line.points[-1].x, line.points[-1].y, line.points[-1].z])
    assert np.linalg.norm(end - [0.35, 0.1, 0.2]) < 0.002, end
    assert len(line.points) > 10 and line.header.frame_id == 'link_base'
    time.sleep(0.5)
    assert np.max(np.abs(robot.last_joints() - before)) < 1e-3, 'a dry run moved the arm'
    wait_for(lambda: 'dry run: planned' in read_log(tmp_path, 'trajectory'), 5.0, 'the dry run log')


def test_confirm_speed_scale_and_table_plane(graph, probe, tmp_path):
    from std_srvs.srv import Trigger

    robot = _graph_with(graph, probe, tmp_path, confirm=True, speed_scale=0.25, min_tcp_height=0.05)
    confirm = probe.create_client(Trigger, '/trajectory/confirm')
    assert confirm.wait_for_service(timeout_sec=10.0)
    # Below the table plane anywhere along the motion: refused before anything moves.
    low = robot.send((0.4, 0.0, 0.03))
    assert robot.final_status(low, 10.0) == GoalStatus.STATUS_ABORTED
    wait_for(
        lambda: 'below the table plane 0.050 m' in read_log(tmp_path, 'trajectory'),
        5.0,
        'the table-plane refusal',
    )
    commanded: list[JointTrajectory] = []
    probe.create_subscription(
        JointTrajectory,
        '/xarm6_traj_controller/joint_trajectory',
        commanded.append,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    before = robot.last_joints()
    key = robot.send((0.35, 0.15, 0.25))
    wait_for(
        lambda: GoalStatus.STATUS_EXECUTING in robot.statuses.get(key, []),
        10.0,
        'EXECUTING (planned, waiting)',
    )
    time.sleep(1.0)
    assert np.max(np.abs(robot.last_joints() - before)) < 1e-3, 'moved before confirmation'
    n = len(robot.joints)
    future = confirm.call_async(Trigger.Request())
    wait_for(future.done, 10.0, 'the confirm service answer')
    assert future.result().success, future.result().message
    assert robot.final_status(key, 30.0) == GoalStatus.STATUS_SUCCEEDED, read_log(
        tmp_path, 'trajectory'
    )
    # speed_scale bounds what is commanded: the trajectory sent to the controller. (The sim's
    # measured speeds also follow it on a quiet machine, but a starved physics thread catches
    # up on wall time and overshoots: that is the stand-in, not the planner.)
    peak = max(abs(v) for msg in commanded for pt in msg.points for v in pt.velocities)
    assert 0.2 < peak <= 0.25 * 2.14 * 1.001, (
        f'commanded joint speed {peak:.3f} rad/s with speed_scale 0.25'
    )
    with robot.lock:
        moved = max(float(np.max(np.abs(v))) for _, _, v in robot.joints[n:])
    assert moved > 0.2, 'the arm did not move'
    again = confirm.call_async(Trigger.Request())
    wait_for(again.done, 10.0, 'the second confirm answer')
    assert not again.result().success  # nothing waits now


def test_a_gripper_that_does_not_answer_aborts_the_keyframe(graph, probe, tmp_path):
    # The motion node looks for the gripper action under a name nobody serves (as on a robot
    # whose driver was started without add_gripper): the arm moves, the keyframe is ABORTED
    # with the reason, never SUCCEEDED by a timer.
    robot = _graph_with(graph, probe, tmp_path, gripper_action_name='/no_gripper/gripper_action')
    key = robot.send((0.35, 0.1, 0.25), gripper_open=0.0)
    assert robot.final_status(key, 20.0) == GoalStatus.STATUS_ABORTED
    reason = 'gripper action server /no_gripper/gripper_action not available'
    wait_for(lambda: reason in read_log(tmp_path, 'trajectory'), 5.0, f'the log: {reason}')


def test_a_keyframe_before_the_robot_is_seen_waits_for_its_first_state(graph, probe, tmp_path):
    # Start-up order on a loaded machine: the motion node is up, the driver's /joint_states not
    # yet matched. The keyframe waits (first_state_wait, 10 s), nothing moves meanwhile, and it
    # runs once the robot is seen, instead of being refused after state_wait (1 s).
    p = _motion_node_alone(graph, probe)
    key = p.send((0.35, 0.05, 0.25))
    time.sleep(2.5)  # longer than state_wait: the keyframe would have been refused by now
    assert p.statuses.get(key, []) == [], 'a keyframe was answered before any robot state'
    graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [share_path('xarm_sim_bridge', 'config', 'sim.yaml')],
            {'camera_rate': 0.0, 'calibration_file': str(tmp_path / 'cam.yaml')},
        )
    )
    assert p.final_status(key, 20.0) == GoalStatus.STATUS_SUCCEEDED, read_log(
        tmp_path, 'trajectory'
    )
    assert 'refused' not in read_log(tmp_path, 'trajectory')
