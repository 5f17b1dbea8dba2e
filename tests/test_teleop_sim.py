"""System test: a replayed VIVE hand drives teleop -> servo -> sim while the recorder writes a bag.

The replay is a scripted hand path (VR standing frame) through a calibrated VR -> base rotation;
the simulated link_tcp must follow the mapped path and the bag must hold the demonstration.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gnfactor_bringup.process_graph import NodeProcess, share_path
from vive_teleop.controller_device import save_replay
from vive_teleop.teleop_mapping import ControllerSample, save_vr_calibration

from support import read_log, wait_for

# VR -z = robot +x, VR -x = robot +y, VR y (up) = robot z.
R_BASE_VR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
HAND0 = np.array([0.1, 1.1, 0.3])
MOVE_VR = np.array([0.0, 0.05, -0.10])  # = +10 cm x, +5 cm z for the robot
PATH_TOLERANCE = 0.01  # m: every TCP sample within 1 cm of the mapped hand path
FINAL_TOLERANCE = 0.005  # m


def hand_script(dt: float = 1 / 90) -> list[ControllerSample]:
    samples, t = [], 0.0
    while t < 6.0:
        s = min(max((t - 1.5) / 2.0, 0.0), 1.0)  # 1.5-3.5 s: move
        pose = np.eye(4)
        pose[:3, 3] = HAND0 + s * MOVE_VR
        samples.append(
            ControllerSample(
                t,
                pose,
                grip=1.0 <= t < 4.5,
                trigger=1.0 if 2.5 <= t < 6 else 0.0,
                keyframe_button=3.0 <= t < 3.2,
                episode_button=(0.5 <= t < 0.7) or (5.0 <= t < 5.2),
            )
        )
        t += dt
    return samples


def expected_path(anchor: np.ndarray, n: int = 200) -> np.ndarray:
    return anchor + np.linspace(0, 1, n)[:, None] * (R_BASE_VR @ MOVE_VR)[None]


def test_replayed_hand_drives_the_sim_and_is_recorded(graph, probe, tmp_path):
    replay = tmp_path / 'hand.csv'
    save_replay(replay, hand_script())
    calib = tmp_path / 'vr.yaml'
    save_vr_calibration(calib, R_BASE_VR)
    episodes = tmp_path / 'episodes'
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    teleop_yaml = share_path('vive_teleop', 'config', 'teleop.yaml')
    robot = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [
                share_path('xarm_sim_bridge', 'config', 'sim.yaml'),
                share_path('xarm_sim_bridge', 'config', 'sim_128x128.yaml'),
            ],
            {'camera_rate': 10.0, 'calibration_file': str(tmp_path / 'cam.yaml')},
        ),
        NodeProcess(
            'xarm_motion', 'servo', [motion_yaml, share_path('xarm_motion', 'config', 'servo.yaml')]
        ),
        NodeProcess('vive_teleop', 'teleop', [teleop_yaml], {'vr_calibration_file': str(calib)}),
        NodeProcess(
            'gnfactor_episodes',
            'record',
            [share_path('gnfactor_episodes', 'config', 'record.yaml')],
            {'output_dir': str(episodes)},
        ),
    )
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    instruction = probe.create_publisher(String, '/gnfactor/instruction', latched)
    instruction.publish(String(data='move the gripper forward and up'))
    tcp: list[tuple[float, np.ndarray]] = []
    lock = threading.Lock()

    def on_tcp(msg: PoseStamped) -> None:
        p = msg.pose.position
        with lock:
            tcp.append((time.monotonic(), np.array([p.x, p.y, p.z])))

    probe.create_subscription(PoseStamped, '/sim/tcp_pose', on_tcp, 10)
    # The stamps of every /joint_states the sim published, to check the bag against.
    published: list[int] = []

    def on_joint_state(msg: JointState) -> None:
        with lock:
            published.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    probe.create_subscription(JointState, '/joint_states', on_joint_state, 1000)
    wait_for(lambda: len(tcp) > 20, 30.0, 'sim TCP poses')
    for service in ('/recorder/start', '/recorder/stop'):
        wait_for(
            lambda s=service: any(n == s for n, _ in probe.get_service_names_and_types()),
            30.0,
            service,
        )
    wait_for(
        lambda: (
            'recorder services ready' in read_log(tmp_path, 'teleop')
            and 'servo ready' in read_log(tmp_path, 'servo')
        ),
        30.0,
        'teleop, its recorder clients and servo',
    )
    time.sleep(2.0)  # let discovery settle both ways (service replies need the client matched)
    anchor = tcp[-1][1]
    t_start = time.monotonic()
    graph(
        NodeProcess(
            'vive_teleop', 'vive', [teleop_yaml], {'device': 'replay', 'replay_file': str(replay)}
        )
    )

    # The replay ends by pressing the episode button: teleop then stops the recording.
    def closed_bags():
        return [b for b in episodes.iterdir() if (b / 'metadata.yaml').exists()]

    try:
        # The recorder's reply (JSON), not teleop's "no answer in 5 s; retrying" line: under
        # load the stop can take longer than that, and the bag is closed only when it answers.
        wait_for(
            lambda: '/recorder/stop: {' in read_log(tmp_path, 'teleop'),
            60.0,
            'the replay to finish and the episode to stop',
        )
        wait_for(lambda: bool(closed_bags()), 30.0, 'the bag closed')
    except pytest.fail.Exception as exc:  # the logs say where the stop press went missing
        pytest.fail(
            f'{exc}\nteleop log:\n{read_log(tmp_path, "teleop")[-3000:]}\nrecord log:\n'
            f'{read_log(tmp_path, "record")[-3000:]}\n'
            f'vive log:\n{read_log(tmp_path, "vive")[-1500:]}'
        )
    assert not robot.failed(), robot.failed()

    with lock:
        during = [p for t, p in tcp if t > t_start]
    path = expected_path(anchor)
    deviation = max(np.min(np.linalg.norm(path - p, axis=1)) for p in during)
    final = np.linalg.norm(during[-1] - path[-1])
    assert deviation < PATH_TOLERANCE, f'TCP left the hand path by {deviation * 1000:.1f} mm'
    assert final < FINAL_TOLERANCE, f'TCP ended {final * 1000:.1f} mm from the mapped hand'

    from gnfactor_episodes.episode_bag import keyframe_marks, read_episode, read_episode_metadata

    bags = [p for p in episodes.iterdir() if p.is_dir() and not p.name.startswith('.')]
    assert len(bags) == 1, f'expected one episode bag, found {bags}'
    meta = read_episode_metadata(bags[0])
    assert meta.get('complete') is True, meta
    counts: dict[str, int] = {}
    recorded: list[int] = []
    for m in read_episode(bags[0]):
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if m.topic == '/joint_states':
            recorded.append(m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec)
    for topic in (
        '/camera/camera/color/image_raw',
        '/camera/camera/aligned_depth_to_color/image_raw',
        '/camera/camera/color/camera_info',
        '/joint_states',
        '/gnfactor/instruction',
    ):
        assert counts.get(topic, 0) > 0, f'{topic} missing from the bag: {counts}'
    # Every state the sim published while the bag recorded is in it. (Not a count at 100 Hz: a
    # starved real-time sim skips ticks, its stamps jumping ahead, so it publishes fewer.)
    with lock:
        window = [t for t in published if recorded[0] <= t <= recorded[-1]]
    assert len(recorded) > 20, recorded
    assert len(recorded) >= len(window), (
        f'the bag has {len(recorded)} /joint_states where the sim published {len(window)} '
        f'between its first and last'
    )
    assert sorted(set(recorded)) == recorded, 'repeated or out-of-order joint states'
    assert len(keyframe_marks(bags[0])) == 1
