"""System test: one expert episode per task through the real graph (`sim` + `trajectory`).

The ExpertAgent asks the sim for (task, variation, seed) on /sim/episode, sends the keyframes
the sim publishes on /sim/expert_keyframes through the motion node, marks each reached
keyframe on /gnfactor/episode/event; the sim's /sim/task_state must then report success.
"""

from __future__ import annotations

import json
import threading
import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from gnfactor_bringup.expert_agent import EVENT_TOPIC, ExpertAgent
from gnfactor_bringup.process_graph import NodeProcess, share_path

from support import read_log, wait_for

# Short variations (1 button, 2 blocks) keep the real-time episodes brief.
CASES = [
    ('open_drawer', 1, 4),
    ('turn_tap', 0, 4),
    ('slide_block', 2, 4),
    ('push_buttons', 1, 4),
    ('stack_blocks', 0, 4),
    ('close_jar', 3, 4),
    ('meat_off_grill', 1, 4),
    ('put_in_drawer', 1, 4),
    ('drag_stick', 2, 4),
    ('sweep_to_dustpan', 0, 4),
    ('kitchen_oven', 1, 4),  # the compact kitchen with distractors, the longest kitchen expert
]


class Listener:
    """Records /gnfactor/instruction, /gnfactor/episode/event and /sim/task_state."""

    def __init__(self, node) -> None:
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.instructions: list[str] = []
        self.events: list[dict] = []
        self.states: list[dict] = []
        node.create_subscription(
            String, '/gnfactor/instruction', lambda m: self._add(self.instructions, m.data), latched
        )
        node.create_subscription(
            String, EVENT_TOPIC, lambda m: self._add(self.events, json.loads(m.data)), reliable
        )
        node.create_subscription(
            String,
            '/sim/task_state',
            lambda m: self._add(self.states, json.loads(m.data)),
            reliable,
        )

    def _add(self, into: list, value) -> None:
        with self.lock:
            into.append(value)


@pytest.fixture
def agent(graph, probe, tmp_path):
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
    expert = ExpertAgent(probe)
    listener = Listener(probe)
    wait_for(
        lambda: expert.keyframes.connected() and expert.episode_pub.get_subscription_count() > 0,
        20.0,
        'sim and trajectory',
    )
    time.sleep(0.5)
    yield expert, listener
    assert not g.failed(), f'a node died: {g.failed()}\n{read_log(tmp_path, "sim")}'


@pytest.mark.parametrize('task, variation, seed', CASES)
def test_expert_solves_the_task_through_the_graph(agent, tmp_path, task, variation, seed):
    expert, listener = agent
    plan = expert.start(task, variation, seed)
    wait_for(
        lambda: any(s.get('episode_id') == plan['episode_id'] for s in listener.states),
        5.0,
        'a task state of the new episode',
    )
    first = next(s for s in listener.states if s.get('episode_id') == plan['episode_id'])
    assert first['success'] is False and first['task'] == task
    result = expert.run(task, variation, seed)
    log = read_log(tmp_path, 'trajectory')
    assert result.statuses == ['SUCCEEDED'] * len(plan['keyframes']), log
    assert result.success, f'task state: {result.last_state}'

    def marks() -> list[dict]:
        with listener.lock:
            return [e for e in listener.events if e.get('episode_id') == result.episode_id]

    wait_for(lambda: len(marks()) == len(plan['keyframes']), 2.0, 'a mark per keyframe')
    assert [e['index'] for e in marks()] == list(range(len(plan['keyframes'])))
    assert all(e['event'] == 'keyframe' for e in marks())
    wait_for(lambda: plan['instruction'] in listener.instructions, 2.0, 'the instruction')
    assert result.instruction == plan['instruction']
    # Rebuilt from the same seed (after an episode), the scene and so the plan are the same.
    assert [k['position'] for k in expert.start(task, variation, seed)['keyframes']] == [
        k['position'] for k in plan['keyframes']
    ]


def test_bad_episode_request_is_reported_and_the_sim_keeps_running(agent, tmp_path):
    expert, listener = agent
    expert.episode_pub.publish(String(data='{"task": "fly", "variation": 0, "seed": 0}'))
    wait_for(
        lambda: any('unknown task' in s.get('error', '') for s in listener.states),
        5.0,
        'an error on /sim/task_state',
    )
    wait_for(
        lambda: "/sim/episode: unknown task 'fly'" in read_log(tmp_path, 'sim'), 5.0, 'the log line'
    )
    assert expert.start('turn_tap', 1, 0)['instruction'] == 'turn right tap'
