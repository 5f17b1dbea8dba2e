"""System tests of `act` (gnfactor_policy): the keyframe loop with a tiny random checkpoint.

The whole graph in sim (sim -> voxelizer -> act -> trajectory -> statuses back), and the failure
cases with the probe standing in for perception and the motion node: no / a wrong checkpoint,
clouds made with other bounds, perception stopping mid-episode, estop during inference.
A random model acts randomly: these tests check the plumbing, not task success.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Bool, Header, String
from visualization_msgs.msg import MarkerArray

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_perception.voxelization import SparseVoxels, VoxelGridSpec
from gnfactor_perception.voxelizer_node import cloud_message

from support import read_log, wait_for

BOUNDS = [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
GRID = 20  # the tiny config
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@pytest.fixture(scope='module')
def tiny_checkpoint(tmp_path_factory):
    """Save a random `tiny` model with gnfactor_policy's own checkpoint writer."""
    import torch

    from gnfactor_policy.checkpoint import save_checkpoint
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel

    torch.manual_seed(1)
    cfg = GNFactorConfig.from_yaml('tiny')
    return save_checkpoint(tmp_path_factory.mktemp('act') / 'tiny', GNFactorModel(cfg), cfg)


def act(checkpoint, name='act', **parameters) -> NodeProcess:
    params = {
        'checkpoint': str(checkpoint),
        'grid_size': GRID,
        'scene_bounds': BOUNDS,
        'precision': 'fp32',
        'num_threads': 1,
        'diagnostics_period': 0.2,
        'wait_warning': 1.0,
        'log_throttle': 1.0,
    }
    params.update(parameters)
    return NodeProcess(
        'gnfactor_policy',
        'act',
        [share_path('gnfactor_policy', 'config', 'act.yaml')],
        params,
        name=name,
    )


class PolicyProbe:
    """Instruction/estop in; keyframes, markers, episode events and act's diagnostics out."""

    def __init__(self, node) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.poses: list[PoseStamped] = []
        self.grippers: list[JointState] = []
        self.markers: list[MarkerArray] = []
        self.events: list[dict] = []
        self.statuses: dict[tuple[int, int], list[int]] = {}
        self.act_state: dict[str, str] = {}
        self.instruction_pub = node.create_publisher(String, '/gnfactor/instruction', LATCHED)
        self.estop_pub = node.create_publisher(Bool, '/gnfactor/estop', LATCHED)
        node.create_subscription(PoseStamped, '/gnfactor/keyframe/pose', self._on_pose, RELIABLE)
        node.create_subscription(
            JointState, '/gnfactor/keyframe/gripper', self._append(self.grippers), RELIABLE
        )
        node.create_subscription(
            MarkerArray, '/gnfactor/policy/markers', self._append(self.markers), RELIABLE
        )
        node.create_subscription(
            String,
            '/gnfactor/policy/episode',
            lambda m: self._append(self.events)(json.loads(m.data)),
            RELIABLE,
        )
        node.create_subscription(GoalStatus, '/gnfactor/keyframe/status', self._on_status, RELIABLE)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _append(self, target: list):
        def cb(msg):
            with self.lock:
                target.append(msg)

        return cb

    def _on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.poses.append(msg)

    def _on_status(self, msg: GoalStatus) -> None:
        with self.lock:
            self.statuses.setdefault(
                (msg.goal_info.stamp.sec, msg.goal_info.stamp.nanosec), []
            ).append(msg.status)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == 'policy: act':
                self.act_state = {kv.key: kv.value for kv in s.values}

    def finished(self) -> dict | None:
        with self.lock:
            return next((e for e in self.events if e.get('event') == 'finished'), None)

    def keyframe_events(self) -> list[dict]:
        with self.lock:
            return [e for e in self.events if e.get('event') == 'keyframe']


class FakeWorld(PolicyProbe):
    """Also stands in for perception, the arm and the motion node.

    Perception: clouds stamped now; the arm: /joint_states; the motion node: each keyframe
    SUCCEEDED after `motion_time`.
    """

    def __init__(self, node, motion_time: float = 0.3) -> None:
        super().__init__(node)
        self.spec = VoxelGridSpec(tuple(BOUNDS), GRID)
        self.cloud_spec = self.spec
        self.clouds_on = True
        self.motion_time = motion_time
        self.lose_poses = 0  # poses to ignore, as if DDS had lost them
        self.cloud_pub = node.create_publisher(
            PointCloud2,
            '/gnfactor/voxels',
            QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.joint_pub = node.create_publisher(JointState, '/joint_states', RELIABLE)
        self.status_pub = node.create_publisher(GoalStatus, '/gnfactor/keyframe/status', RELIABLE)
        self.diag_pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.cloud_stamps: list[float] = []
        node.create_timer(0.05, self._joints)
        node.create_timer(0.1, self._cloud)

    def _now(self):
        return self.node.get_clock().now()

    def _joints(self) -> None:
        msg = JointState(
            name=[f'joint{i}' for i in range(1, 7)] + ['drive_joint'], position=[0.0] * 7
        )
        msg.header.stamp = self._now().to_msg()
        self.joint_pub.publish(msg)

    def use_cloud_spec(self, spec: VoxelGridSpec) -> None:
        """Publish clouds under `spec` from now on.

        A cloud of the old spec being built in the timer thread is published (and stamped) before
        this returns.
        """
        with self.lock:
            self.cloud_spec = spec

    def _cloud(self) -> None:
        if not self.clouds_on:
            return
        with self.lock:  # one cloud per spec switch: see use_cloud_spec
            spec = self.cloud_spec
            rng = np.random.default_rng(len(self.cloud_stamps))
            idx = np.unique(rng.integers(0, spec.num_cells, 300))
            xyz = spec.cell_centres(spec.unravel_index(idx)).astype(np.float32)
            sparse = SparseVoxels(
                idx, np.ones(len(idx), np.int64), np.zeros((len(idx), 3), np.float32), xyz
            )
            now = self._now()
            self.cloud_pub.publish(
                cloud_message(sparse, spec, Header(stamp=now.to_msg(), frame_id='link_base'))
            )
            self.cloud_stamps.append(now.nanoseconds * 1e-9)

    def _on_pose(self, msg: PoseStamped) -> None:
        super()._on_pose(msg)
        with self.lock:
            if self.lose_poses > 0:
                self.lose_poses -= 1
                return
        stamp = msg.header.stamp
        self._status(stamp, GoalStatus.STATUS_EXECUTING)
        threading.Timer(
            self.motion_time, self._status, (stamp, GoalStatus.STATUS_SUCCEEDED)
        ).start()

    def _status(self, stamp, code) -> None:
        status = GoalStatus(status=code)
        status.goal_info.stamp = stamp
        self.status_pub.publish(status)

    def voxelizer_diagnostics(self, bounds, grid) -> None:
        values = [
            KeyValue(key='scene_bounds', value=str(list(bounds))),
            KeyValue(key='grid_size', value=str(grid)),
        ]
        self.diag_pub.publish(
            DiagnosticArray(
                status=[DiagnosticStatus(name='voxelizer: /gnfactor/voxels', values=values)]
            )
        )


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def test_whole_graph_in_sim_runs_an_episode_within_its_budget(
    graph, probe, tmp_path, tiny_checkpoint
):
    calibration = tmp_path / 'cam.yaml'
    graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [share_path('xarm_sim_bridge', 'config', 'sim.yaml')],
            {
                'camera_rate': 5.0,
                'image_width': 128,
                'image_height': 128,
                'focal_length': 123.0,
                'calibration_file': str(calibration),
                'task': '',
            },
        )
    )
    wait_for(calibration.exists, 30.0, 'the sim to write its calibration file')
    g = graph(
        NodeProcess(
            'gnfactor_perception',
            'voxelizer',
            [share_path('gnfactor_perception', 'config', 'voxelizer.yaml')],
            {'calibration_files': [str(calibration)], 'scene_bounds': BOUNDS, 'grid_size': GRID},
        ),
        NodeProcess(
            'xarm_motion', 'trajectory', [share_path('xarm_motion', 'config', 'trajectory.yaml')]
        ),
        act(tiny_checkpoint, keyframe_budget=3),
    )
    p = PolicyProbe(probe)
    wait_for(lambda: p.act_state.get('state') == 'idle', 40.0, 'act up and idle (its diagnostics)')
    # The motion node can refuse a keyframe at once: its one status must not go out before this
    # probe has discovered the publisher (seen missing under CI load).
    wait_for(
        lambda: (
            probe.count_publishers('/gnfactor/keyframe/status') >= 1
            and probe.count_publishers('/gnfactor/keyframe/pose') >= 1
        ),
        20.0,
        "this probe to discover trajectory's status and act's pose publishers",
    )
    p.instruction_pub.publish(String(data='push the red button'))
    deadline = time.monotonic() + 60.0
    while p.finished() is None:
        if time.monotonic() > deadline:
            pytest.fail(
                'no finished episode within 60 s; act log:\n'
                + read_log(tmp_path, 'act')[-4000:]
                + '\ntrajectory log:\n'
                + read_log(tmp_path, 'trajectory')[-2000:]
            )
        time.sleep(0.05)
    assert not g.failed(), f'a node died: {g.failed()}\n{read_log(tmp_path, "act")}'
    done = p.finished()
    assert done['reason'] == 'budget' and done['keyframes'] == 3, done
    assert len(done['outcomes']) == 3 and set(done['outcomes']) <= {'SUCCEEDED', 'ABORTED'}
    # This seeded random model aims outside the arm's workspace (x > 0.9 m): the motion node
    # ABORTs, and the loop must still go on to the next keyframe.
    assert 'ABORTED' in done['outcomes'][:2], done
    with p.lock:
        poses, grippers = list(p.poses), list(p.grippers)
    # A keyframe the motion node has not answered is published again with its stamp (resend_period):
    # the budget counts stamps.
    stamps = sorted({_stamp_s(m.header.stamp) for m in poses})
    assert len(stamps) == 3, 'exactly the budget of keyframes is published'
    assert sorted({_stamp_s(m.header.stamp) for m in grippers}) == stamps
    poses = [next(m for m in poses if _stamp_s(m.header.stamp) == t) for t in stamps]
    spec = VoxelGridSpec(tuple(BOUNDS), GRID)
    for pose in poses:
        pos = pose.pose.position
        assert pose.header.frame_id == 'link_base'
        assert np.all(np.array([pos.x, pos.y, pos.z]) >= spec.lower) and np.all(
            np.array([pos.x, pos.y, pos.z]) < spec.upper
        )
        # Every keyframe got EXECUTING then a final status from the motion node, stamp-matched.
        key = (pose.header.stamp.sec, pose.header.stamp.nanosec)
        assert p.statuses[key][-1] in (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED)
    # The loop went on after each final status, including ABORTED ones (outcomes of all 3).
    events = p.keyframe_events()
    assert [e['index'] for e in events] == [0, 1, 2]
    markers = p.markers[-1].markers
    assert [m.type for m in markers] == [0, 0, 0, 6] and len(
        markers[3].points
    ) == 20  # 3 ARROWs + CUBE_LIST
    assert all(m.header.frame_id == 'link_base' for m in markers)


def test_no_or_wrong_checkpoint_stops_start_up(graph, tmp_path, tiny_checkpoint):
    import shutil

    corrupted = shutil.copytree(tiny_checkpoint, tmp_path / 'corrupted')
    data = bytearray((corrupted / 'model.safetensors').read_bytes())
    data[-5] ^= 0xFF
    (corrupted / 'model.safetensors').write_bytes(bytes(data))
    g = graph(
        act('', name='act_none'),
        act(corrupted, name='act_corrupted'),
        act(tiny_checkpoint, name='act_grid', grid_size=100),
    )
    wait_for(lambda: len(g.failed()) == 3, 40.0, 'all three act processes to exit')
    assert set(g.failed().values()) == {1}
    assert 'no checkpoint given' in read_log(tmp_path, 'act_none')
    assert 'corrupted' in read_log(tmp_path, 'act_corrupted')
    assert "the voxelizer's grid size 100 differs from the checkpoint's 20" in read_log(
        tmp_path, 'act_grid'
    )


@pytest.fixture
def world(graph, probe, tiny_checkpoint):
    """`world(**act_parameters)`: act with the tiny checkpoint, the probe as everything else."""

    def start(**parameters) -> FakeWorld:
        w = FakeWorld(probe)
        graph(act(tiny_checkpoint, **parameters))
        wait_for(lambda: w.act_state.get('state') == 'idle', 40.0, 'act up and idle')
        return w

    return start


def test_mismatched_clouds_are_refused_until_they_match(world, tmp_path):
    w = world(keyframe_budget=2)
    # A voxelizer with other bounds. (Switched under the cloud timer's lock: a good cloud built
    # before the switch but stamped after the instruction would be a valid observation.)
    w.use_cloud_spec(VoxelGridSpec((0.0, -0.5, 0.0, 1.0, 0.5, 1.0), GRID))
    w.instruction_pub.publish(String(data='open the drawer'))
    wait_for(lambda: 'cloud refused' in read_log(tmp_path, 'act'), 10.0, 'the cloud refusal')
    assert 'do not lie in their cells' in read_log(tmp_path, 'act')
    w.voxelizer_diagnostics(w.cloud_spec.bounds, GRID)
    wait_for(
        lambda: 'the voxelizer runs with scene_bounds [0.0' in read_log(tmp_path, 'act'),
        10.0,
        'the diagnostics mismatch error',
    )
    w.use_cloud_spec(
        w.spec
    )  # good clouds, but the voxelizer still reports other bounds: act on nothing
    time.sleep(1.0)
    assert not w.poses
    # act's diagnostics come once a second: wait for one sent after the refusals.
    wait_for(
        lambda: w.act_state.get('clouds_refused', '0') != '0',
        3.0,
        'clouds_refused in the diagnostics',
    )
    w.voxelizer_diagnostics(BOUNDS, GRID)
    wait_for(lambda: w.finished() is not None, 20.0, 'the episode with matching clouds')
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 2


def test_perception_stopping_mid_episode_waits_and_resumes(world, tmp_path):
    w = world(keyframe_budget=3)
    w.instruction_pub.publish(String(data='stack the blocks'))
    wait_for(lambda: len(w.poses) == 1, 20.0, 'keyframe 0')
    w.clouds_on = False
    wait_for(
        lambda: (
            'waiting for a voxel cloud stamped after the last keyframe' in read_log(tmp_path, 'act')
        ),
        10.0,
        'the waiting message',
    )
    assert len(w.poses) == 1, 'no keyframe without a fresh observation'
    status_done = time.time()
    w.clouds_on = True
    wait_for(lambda: w.finished() is not None, 20.0, 'the episode to finish after clouds return')
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 3
    # Each keyframe acted on a cloud stamped after the previous keyframe finished.
    assert _stamp_s(w.poses[1].header.stamp) > status_done
    assert float(w.act_state['latency_ms last']) > 0


def test_estop_during_inference_publishes_nothing_after_it(world, tmp_path):
    w = world(keyframe_budget=3, debug_inference_delay=2.0)
    w.instruction_pub.publish(String(data='turn the tap'))
    wait_for(lambda: w.act_state.get('state') == 'inferring', 10.0, 'an inference in flight')
    w.estop_pub.publish(Bool(data=True))
    wait_for(lambda: w.finished() is not None, 5.0, 'the episode to end on estop')
    assert w.finished()['reason'] == 'estop'
    wait_for(lambda: 'result dropped' in read_log(tmp_path, 'act'), 5.0, 'the dropped inference')
    time.sleep(0.5)
    assert not w.poses and not w.grippers, 'a keyframe was published after the estop'
    # act's diagnostics come once a second: wait for the one after the drop.
    wait_for(lambda: w.act_state.get('dropped_results') != '0', 3.0, 'diagnostics after the drop')
    assert w.act_state['dropped_results'] == '1'


def test_a_keyframe_the_motion_node_never_heard_is_published_again(world, tmp_path):
    w = world(keyframe_budget=2, resend_period=0.5)
    w.lose_poses = 2  # the first keyframe is lost twice
    w.instruction_pub.publish(String(data='open the drawer'))
    wait_for(lambda: w.finished() is not None, 20.0, 'the episode despite the lost keyframes')
    assert w.finished()['reason'] == 'budget' and w.finished()['outcomes'] == ['SUCCEEDED'] * 2
    with w.lock:
        stamps = [_stamp_s(m.header.stamp) for m in w.poses]
        gripper_stamps = [_stamp_s(m.header.stamp) for m in w.grippers]
    # Three copies of keyframe 0 (same stamp), then keyframe 1 once: it was answered at once.
    assert len(stamps) == 4 and len(set(stamps[:3])) == 1 and stamps[3] > stamps[0], stamps
    assert gripper_stamps == stamps
    assert [e['index'] for e in w.keyframe_events()] == [0, 1], 'a repeat is not a new keyframe'
    log = read_log(tmp_path, 'act')
    assert (
        'keyframe 0: no status from the motion node 0.5 s after publishing it; published again, '
        'same stamp (repeat 2)' in log
    ), log
    assert 'repeat 3' not in log
    wait_for(lambda: w.act_state.get('keyframes resent') == '2', 3.0, "diagnostics' resend count")


def test_the_keyframe_budget_set_at_run_time_counts_from_the_next_episode(world, probe, tmp_path):
    # evaluate sets each task's own budget through act's standard parameter services (`ros2
    # param set /act keyframe_budget N` does the same); the other parameters stay read only.
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    w = world(keyframe_budget=3)
    client = AsyncParameterClient(probe, 'act')
    assert client.wait_for_services(timeout_sec=10.0)

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        wait_for(future.done, 10.0, f'the answer to {name}')
        return future.result().results[0]

    refused = set_parameter('keyframe_budget', 0)
    assert not refused.successful and 'keyframe_budget must be an integer >= 1, got 0' in (
        refused.reason
    )
    assert not set_parameter('top_k', 5).successful  # read only
    assert set_parameter('keyframe_budget', 1).successful
    w.instruction_pub.publish(String(data='open the drawer'))
    wait_for(lambda: w.finished() is not None, 20.0, 'the episode')
    started = next(e for e in w.events if e['event'] == 'started')
    assert started['budget'] == 1
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 1
    assert 'keyframe_budget is now 1 keyframes (from the next episode)' in read_log(tmp_path, 'act')


def test_the_instruction_parameter_starts_an_episode_without_the_topic(
    graph, probe, tmp_path, tiny_checkpoint
):
    """robot.launch.py's instruction:= (act's `instruction` parameter) starts an episode.

    Nothing is published on /gnfactor/instruction, and the episode still starts and runs to its
    budget.
    """
    w = FakeWorld(probe)
    seen: set[str] = set()  # act's diagnostics name the running episode's instruction
    probe.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: seen.update(
            kv.value
            for s in m.status
            if s.name == 'policy: act'
            for kv in s.values
            if kv.key == 'instruction'
        ),
        10,
    )
    graph(
        act(
            tiny_checkpoint,
            keyframe_budget=2,
            instruction='push the lime button',
            debug_inference_delay=0.5,
        )
    )  # keeps the episode running for several diagnostics
    wait_for(lambda: w.finished() is not None, 60.0, 'the episode the parameter started')
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 2
    assert 'push the lime button' in seen, seen
    assert "start-up instruction 'push the lime button'" in read_log(tmp_path, 'act')


@pytest.fixture(scope='module')
def carded_checkpoint(tiny_checkpoint, tmp_path_factory):
    """Save the tiny checkpoint's weights with a model card: trained on two button instructions."""
    from gnfactor_policy.card import ModelCard
    from gnfactor_policy.checkpoint import load_model, save_checkpoint

    model, cfg, _ = load_model(tiny_checkpoint, with_field=True)
    card = ModelCard(
        config={'name': cfg.name},
        training={'steps': 0},
        data={
            'episodes': 2,
            'tasks': [
                {
                    'task': 'push_buttons',
                    'variations': [1, 3],
                    'instructions': ['push the gray button', 'push the lime button'],
                    'demonstrations': 2,
                }
            ],
        },
    )
    return save_checkpoint(tmp_path_factory.mktemp('card') / 'tiny', model, cfg, card=card)


def test_an_untrained_instruction_is_warned_about_and_acted_on_by_default(
    graph, probe, tmp_path, carded_checkpoint
):
    w = FakeWorld(probe)
    graph(act(carded_checkpoint, keyframe_budget=1, debug_inference_delay=0.5))
    wait_for(lambda: w.act_state.get('state') == 'idle', 40.0, 'act up and idle')
    log = read_log(tmp_path, 'act')
    assert 'model card: tiny, 0 steps; trained on push_buttons (2 variations, 2 demos)' in log
    assert w.act_state['model_card'] == 'yes' and w.act_state['trained_instructions'] == '2'
    w.instruction_pub.publish(String(data='push the red button'))
    wait_for(lambda: w.finished() is not None, 30.0, 'the episode of the untrained instruction')
    started = next(e for e in w.events if e['event'] == 'started')
    assert started['trained'] is False and 'push the gray button' in started['nearest_trained']
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 1
    log = read_log(tmp_path, 'act')
    assert "instruction 'push the red button' is not one the checkpoint was trained on" in log
    assert "'push the lime button'" in log
    wait_for(lambda: w.act_state.get('untrained_instructions') == '1', 3.0, 'the diagnostics')
    assert w.act_state['instruction_trained'] == 'false'
    assert 'push the lime button' in json.loads(w.act_state['nearest_trained_instructions'])


def test_refuse_unknown_instructions_moves_nothing_until_a_trained_one_comes(
    graph, probe, tmp_path, carded_checkpoint, tiny_checkpoint
):
    w = FakeWorld(probe)
    g = graph(
        act(carded_checkpoint, keyframe_budget=1, refuse_unknown_instructions=True),
        act(tiny_checkpoint, name='act_no_card', refuse_unknown_instructions=True),
    )
    wait_for(lambda: w.act_state.get('state') == 'idle', 40.0, 'act up and idle')
    w.instruction_pub.publish(String(data='push the red button'))
    wait_for(lambda: any(e['event'] == 'refused' for e in w.events), 10.0, 'the refusal')
    refused = next(e for e in w.events if e['event'] == 'refused')
    assert 'not an instruction the checkpoint was trained on' in refused['reason']
    time.sleep(1.5)  # a refused instruction starts nothing: no keyframe comes
    assert not w.poses and not any(e['event'] == 'started' for e in w.events)
    assert 'refused: not an instruction the checkpoint was trained on' in read_log(tmp_path, 'act')
    w.instruction_pub.publish(String(data='Push the lime button.'))
    wait_for(lambda: w.finished() is not None, 30.0, 'the episode of the trained instruction')
    assert w.finished()['reason'] == 'budget' and len(w.poses) == 1
    # Refusing needs a card to refuse by: without one act does not start.
    wait_for(lambda: 'act_no_card' in g.failed(), 40.0, 'act without a card to exit')
    assert 'refuse_unknown_instructions is true but checkpoint' in read_log(tmp_path, 'act_no_card')
