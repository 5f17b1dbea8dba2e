"""Untrusted input to `act` (gnfactor_policy): instructions, /joint_states, clouds, diagnostics.

One act process (the tiny random checkpoint) serves the whole module; the probe stands in for
perception, the arm and the motion node. After every bad input act must be alive, refuse it
with a clear reason in its log, publish no keyframe from it, and still run an episode.
Run: . scripts/env.sh && python -m pytest -q tests/test_untrusted_inputs_policy.py
"""

from __future__ import annotations

import array
import copy
import json
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header, String

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_perception.voxelization import SparseVoxels, VoxelGridSpec
from gnfactor_perception.voxelizer_node import cloud_message

from support import wait_for
from untrusted_support import ModuleGraph, ModuleProbe

BOUNDS = [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
GRID = 20  # the tiny config
CACHE = 8  # act's instruction_cache_size here
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
JOINTS = [f'joint{i}' for i in range(1, 7)] + ['drive_joint']


class World:
    """The probe as perception, the arm and the motion node; both streams can be switched off.

    Perception: clouds stamped now, 10 Hz; the arm: /joint_states, 20 Hz; the motion node:
    EXECUTING at once, SUCCEEDED 0.1 s later.
    """

    def __init__(self, node) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.stream_lock = threading.Lock()
        self.spec = VoxelGridSpec(tuple(BOUNDS), GRID)
        self.joints_on = self.clouds_on = True
        self.poses: list[PoseStamped] = []
        self.events: list[dict] = []
        self.act: dict[str, str] = {}
        self.instruction_pub = node.create_publisher(String, '/gnfactor/instruction', LATCHED)
        self.cloud_pub = node.create_publisher(
            PointCloud2,
            '/gnfactor/voxels',
            QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.joint_pub = node.create_publisher(JointState, '/joint_states', RELIABLE)
        self.status_pub = node.create_publisher(GoalStatus, '/gnfactor/keyframe/status', RELIABLE)
        self.diag_pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        node.create_subscription(PoseStamped, '/gnfactor/keyframe/pose', self._on_pose, RELIABLE)
        node.create_subscription(JointState, '/gnfactor/keyframe/gripper', lambda m: None, RELIABLE)
        node.create_subscription(String, '/gnfactor/policy/episode', self._on_event, RELIABLE)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        node.create_timer(0.05, self._joints)
        node.create_timer(0.1, self._cloud)

    def joint_state(self, names=JOINTS, positions=None) -> JointState:
        msg = JointState(
            name=list(names), position=[0.0] * len(names) if positions is None else list(positions)
        )
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

    def streams(self, joints: bool | None = None, clouds: bool | None = None) -> None:
        """Switch the streams.

        A message being built in a timer thread is published before this returns (so none is stamped
        after a switch-off).
        """
        with self.stream_lock:
            self.joints_on = self.joints_on if joints is None else joints
            self.clouds_on = self.clouds_on if clouds is None else clouds

    def _joints(self) -> None:
        with self.stream_lock:
            if self.joints_on:
                self.joint_pub.publish(self.joint_state())

    def good_cloud(self) -> PointCloud2:
        rng = np.random.default_rng(len(self.events))
        idx = np.unique(rng.integers(0, self.spec.num_cells, 300))
        xyz = self.spec.cell_centres(self.spec.unravel_index(idx)).astype(np.float32)
        sparse = SparseVoxels(
            idx, np.ones(len(idx), np.int64), np.zeros((len(idx), 3), np.float32), xyz
        )
        return cloud_message(
            sparse,
            self.spec,
            Header(stamp=self.node.get_clock().now().to_msg(), frame_id='link_base'),
        )

    def _cloud(self) -> None:
        with self.stream_lock:
            if self.clouds_on:
                self.cloud_pub.publish(self.good_cloud())

    def _on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.poses.append(msg)
        for code, delay in ((GoalStatus.STATUS_EXECUTING, 0.0), (GoalStatus.STATUS_SUCCEEDED, 0.1)):
            status = GoalStatus(status=code)
            status.goal_info.stamp = msg.header.stamp
            threading.Timer(delay, self.status_pub.publish, (status,)).start()

    def _on_event(self, msg: String) -> None:
        with self.lock:
            self.events.append(json.loads(msg.data))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == 'policy: act':
                self.act = {kv.key: kv.value for kv in s.values}

    def finished(self, instruction: str) -> list[dict]:
        with self.lock:
            return [
                e
                for e in self.events
                if e.get('event') == 'finished' and e.get('instruction') == instruction
            ]

    def started(self, instruction: str) -> bool:
        with self.lock:
            return any(
                e.get('event') == 'started' and e.get('instruction') == instruction
                for e in self.events
            )

    def n_poses(self) -> int:
        with self.lock:
            return len(self.poses)


def rss_kib(pid: int) -> int:
    with open(f'/proc/{pid}/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS:'))


@pytest.fixture(scope='module')
def env(tmp_path_factory):
    import torch

    from gnfactor_policy.checkpoint import save_checkpoint
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel

    base = tmp_path_factory.mktemp('untrusted_policy')
    torch.manual_seed(1)
    cfg = GNFactorConfig.from_yaml('tiny')
    checkpoint = save_checkpoint(base / 'tiny', GNFactorModel(cfg), cfg)
    graph = ModuleGraph(base)
    probe = ModuleProbe('untrusted_policy_probe')
    world = World(probe.node)
    g = graph.start(
        NodeProcess(
            'gnfactor_policy',
            'act',
            [share_path('gnfactor_policy', 'config', 'act.yaml')],
            {
                'checkpoint': str(checkpoint),
                'grid_size': GRID,
                'scene_bounds': BOUNDS,
                'precision': 'fp32',
                'num_threads': 1,
                'diagnostics_period': 0.2,
                'wait_warning': 1.0,
                'log_throttle': 1.0,
                'keyframe_budget': 1,
                'instruction_cache_size': CACHE,
            },
        )
    )
    wait_for(lambda: world.act.get('state') == 'idle', 60.0, 'act up and idle')
    wait_for(
        lambda: (
            probe.node.count_publishers('/gnfactor/keyframe/pose') >= 1
            and world.cloud_pub.get_subscription_count() >= 1
        ),
        20.0,
        'act and the probe to discover each other',
    )
    yield SimpleNamespace(graph=graph, world=world, pid=g.processes['act'].pid)
    graph.stop()
    probe.close()


def run_episode(env, instruction: str, timeout: float = 30.0) -> dict:
    """Publish `instruction` and wait for its episode (budget 1) to finish; returns the event."""
    w = env.world
    before = len(w.finished(instruction))
    w.instruction_pub.publish(String(data=instruction))
    try:
        wait_for(
            lambda: len(w.finished(instruction)) > before,
            timeout,
            f'the episode {instruction!r} to finish',
        )
    except BaseException:
        print('--- act log:\n' + env.graph.log('act')[-4000:])
        raise
    return w.finished(instruction)[-1]


def assert_alive(env) -> None:
    assert env.graph.alive('act'), f'act died:\n{env.graph.log("act")[-4000:]}'


def test_instruction_cache_stays_bounded(env):
    w = env.world
    assert run_episode(env, 'push button 0')['reason'] == 'budget'
    rss_start = rss_kib(env.pid)
    for i in range(1, 3 * CACHE):
        assert run_episode(env, f'push button {i}')['reason'] == 'budget'
    wait_for(
        lambda: (
            w.act.get('instructions_cached') == str(CACHE)
            and w.act.get('episode') == str(3 * CACHE)
        ),
        10.0,
        f'diagnostics after the episodes ({w.act})',
    )
    assert w.act['instruction_cache_size'] == str(CACHE)
    assert w.act['instruction_cache_bytes'] == str(CACHE * 77 * 32 * 4)  # tokens x width float32
    # A generous bound: RSS noise is megabytes; an unbounded per-instruction structure is not seen
    # here by RSS (10 KB entries), but by the count above.
    assert rss_kib(env.pid) - rss_start < 50_000
    assert_alive(env)


def test_too_long_instruction_is_refused_and_the_episode_goes_on(env):
    w = env.world
    w.streams(clouds=False)
    w.instruction_pub.publish(String(data='open the drawer'))
    wait_for(lambda: w.started('open the drawer'), 20.0, 'the episode to start')
    poses = w.n_poses()
    w.instruction_pub.publish(String(data='push' * 1250))
    env.graph.wait_log(
        'act', '/gnfactor/instruction refused: instruction too long: 5000 characters, at most 512'
    )
    wait_for(lambda: any(e.get('event') == 'refused' for e in w.events), 10.0, 'the refused event')
    refused = next(e for e in w.events if e.get('event') == 'refused')
    assert refused['instruction'] == ('push' * 1250)[:80] + '...'
    wait_for(
        lambda: w.act.get('instructions_refused') == '1', 10.0, 'the refusal in the diagnostics'
    )
    assert w.act['instruction'] == 'open the drawer' and w.act['state'] == 'waiting for observation'
    assert w.n_poses() == poses
    w.streams(clouds=True)
    wait_for(lambda: w.finished('open the drawer'), 20.0, 'the episode to finish')
    assert w.finished('open the drawer')[-1]['reason'] == 'budget'
    assert_alive(env)


def test_bad_joint_states_never_become_proprio(env):
    w = env.world
    w.streams(joints=False, clouds=False)
    w.instruction_pub.publish(String(data='turn the tap'))
    wait_for(lambda: w.started('turn the tap'), 20.0, 'the episode to start')
    # More than wait_warning (1 s) after the start, so the last good /joint_states is stale.
    env.graph.wait_log(
        'act', 'keyframe 0: waiting for a voxel cloud stamped after the episode start'
    )
    poses = w.n_poses()
    bad = [
        (JOINTS, [0.0] * 6 + [float('nan')], 'drive_joint position is nan'),
        (JOINTS, [0.0] * 6 + [float('inf')], 'drive_joint position is inf'),
        (
            JOINTS,
            [0.0] * 6 + [5.0],
            'drive_joint position 5 rad is outside [-0.10, 0.95] '
            "(the gripper's range 0 .. 0.85 +- 0.1)",
        ),
        (JOINTS, [0.0] * 3, 'name has 7 entries but position has 3'),
        (JOINTS[:6], [0.0] * 6, "no drive_joint in name ['joint1'"),
        (['drive_joint', 'drive_joint'], [0.0, 0.0], 'drive_joint is named 2 times'),
    ]
    for names, positions, reason in bad:
        w.joint_pub.publish(w.joint_state(names, positions))
        env.graph.wait_log('act', f'/joint_states refused: {reason}')
    assert '; not used as proprio' in env.graph.log('act')
    for _ in range(500):  # a flood of them: throttled log, the node keeps up
        w.joint_pub.publish(w.joint_state(JOINTS, [0.0] * 6 + [float('nan')]))
    w.streams(clouds=True)
    env.graph.wait_log('act', 'keyframe 0: waiting for recent /joint_states')
    assert w.n_poses() == poses, 'a keyframe was inferred from a refused /joint_states'
    assert not w.finished('turn the tap')
    wait_for(
        lambda: int(w.act.get('joint_states_refused', 0)) >= len(bad) + 1,
        10.0,
        'the refusals counted',
    )
    assert env.graph.log('act').count('drive_joint position is nan') < 20  # throttled
    w.streams(joints=True)
    wait_for(lambda: w.finished('turn the tap'), 20.0, 'the episode once good /joint_states return')
    assert w.finished('turn the tap')[-1]['reason'] == 'budget'
    assert_alive(env)


def _bad_cloud(world: World, what: str) -> PointCloud2:
    msg = world.good_cloud()
    points = np.frombuffer(bytes(msg.data), np.uint8).copy()
    floats = points.view(np.float32)
    if what == 'nan_xyz':
        floats[10 * 10] = np.nan  # point 10's x (10 floats per 40-byte point)
    elif what == 'nan_rgb':
        floats[10 * 10 + 4] = np.nan  # point 10's mean_r
    elif what == 'future':
        msg.header.stamp.sec += 100
    elif what == 'frame':
        msg.header.frame_id = 'camera_color_optical_frame'
    elif what == 'truncated':
        points = points[:-7]
    elif what == 'datatype':
        msg.fields = copy.deepcopy(msg.fields)  # not the shared CLOUD_FIELDS of good clouds
        msg.fields[0].datatype = 8  # x as float64
    msg.data = array.array('B', points.tobytes())
    return msg


def test_bad_clouds_are_refused_and_never_acted_on(env):
    w = env.world
    w.streams(clouds=False)
    w.instruction_pub.publish(String(data='stack the blocks'))
    wait_for(
        lambda: w.started('stack the blocks') and w.act.get('state') == 'waiting for observation',
        20.0,
        'the episode to wait for a cloud',
    )
    poses, refused = w.n_poses(), int(w.act.get('clouds_refused', 0))
    reasons = {
        'nan_xyz': 'voxel cloud has 1 points with a NaN or infinite x, y or z',
        'nan_rgb': (
            'voxel cloud has 1 points whose mean_r, mean_g, mean_b are not finite values in [-1, 1]'
        ),
        'future': "header.stamp is 100 s after this node's clock",
        'frame': "header.frame_id is 'camera_color_optical_frame', expected 'link_base'",
        'truncated': 'bytes, expected point_step * width * height = 40 * ',
        'datatype': "voxel cloud field 'x' has datatype 8, expected 7",
    }
    for what, reason in reasons.items():
        w.cloud_pub.publish(_bad_cloud(w, what))
        wait_for(
            lambda r=reason: any(
                r in line
                for line in env.graph.log('act').splitlines()
                if '/gnfactor/voxels: cloud refused: ' in line
            ),
            20.0,
            f'the refusal {reason!r}',
        )
    wait_for(
        lambda: int(w.act.get('clouds_refused', 0)) >= refused + len(reasons),
        10.0,
        'the refusals counted',
    )
    assert w.n_poses() == poses and not w.finished('stack the blocks')
    w.streams(clouds=True)
    wait_for(lambda: w.finished('stack the blocks'), 20.0, 'the episode with good clouds')
    assert w.finished('stack the blocks')[-1]['reason'] == 'budget'
    assert_alive(env)


def test_unparsable_voxelizer_diagnostics_refuse_clouds_until_good_ones(env):
    w = env.world
    values = [
        KeyValue(key='scene_bounds', value='[' * 100000),
        KeyValue(key='grid_size', value=str(GRID)),
    ]
    w.diag_pub.publish(
        DiagnosticArray(
            status=[DiagnosticStatus(name='voxelizer: /gnfactor/voxels', values=values)]
        )
    )
    env.graph.wait_log(
        'act', 'voxelizer scene_bounds is 100000 characters long (at most 200); refusing its clouds'
    )
    good = [
        KeyValue(key='scene_bounds', value=str(BOUNDS)),
        KeyValue(key='grid_size', value=str(GRID)),
    ]
    w.diag_pub.publish(
        DiagnosticArray(status=[DiagnosticStatus(name='voxelizer: /gnfactor/voxels', values=good)])
    )
    env.graph.wait_log('act', 'bounds and grid match again')
    assert run_episode(env, 'push the lime button')['reason'] == 'budget'
    wait_for(
        lambda: w.act.get('callback_errors') == '0' and w.act.get('state') == 'idle',
        10.0,
        f'act idle with no callback errors ({w.act})',
    )
    assert_alive(env)
