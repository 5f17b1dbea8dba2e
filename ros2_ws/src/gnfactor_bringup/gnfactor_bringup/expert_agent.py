"""The scripted expert on the ROS graph: starts a sim episode and sends its keyframes.

A plain class driven by any rclpy node with a spinning executor (used by the collect and
evaluate commands and the system test). It talks only through the topics of docs/interfaces.md:
/sim/episode -> sim; /sim/expert_keyframes, /sim/task_state <- sim; keyframes via
KeyframeClient (/gnfactor/keyframe/pose + /gripper, one stamp, status on /status); and a
keyframe mark {"event": "keyframe", "index": i, ...} on /gnfactor/episode/event each time a
keyframe is reached, which the recorder stores.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gnfactor_episodes.events import keyframe_event

from .expert_noise import approach_rng, perturb_approach
from .keyframe_client import KeyframeClient, KeyframeGoal

EVENT_TOPIC = '/gnfactor/episode/event'


@dataclass
class ExpertEpisode:
    """Outcome of one expert episode over ROS: keyframe statuses and the sim's success flag."""

    task: str
    variation: int
    seed: int
    episode_id: str
    instruction: str = ''
    statuses: list[str] = field(default_factory=list)
    success: bool = False
    last_state: dict = field(default_factory=dict)
    approach_shifts: list[list[float]] = field(default_factory=list)  # m, link_base


SETTLE = 0.1  # s of sim time after an episode build before the first keyframe
# The fields every /sim/task_state carries; the others are the task's own (docs/interfaces.md).
TASK_STATE_BOOKKEEPING = frozenset(
    ('task', 'variation', 'seed', 'episode_id', 'instruction', 'success', 'sim_time', 'stamp')
)


class ExpertAgent:
    """Runs (task, variation, seed) episodes with the sim's scripted expert."""

    def __init__(
        self, node: Node, distractor_pool: Sequence[str] = (), counterpart: bool = False
    ) -> None:
        """distractor_pool, counterpart: sent with every episode request (collect's options)."""
        self.node = node
        self.distractor_pool = list(distractor_pool)
        self.counterpart = bool(counterpart)
        self.keyframes = KeyframeClient(node)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.episode_pub = node.create_publisher(String, '/sim/episode', latched)
        self.event_pub = node.create_publisher(String, EVENT_TOPIC, reliable)
        self._cond = threading.Condition()
        self._plans: dict[str, dict] = {}
        self._states: dict[str, dict] = {}
        node.create_subscription(String, '/sim/expert_keyframes', self._on_plan, latched)
        node.create_subscription(String, '/sim/task_state', self._on_state, reliable)
        self._joint_stamp = -1.0  # s, the newest /joint_states stamp seen (sim time)
        node.create_subscription(JointState, '/joint_states', self._on_joints, reliable)

    def _on_joints(self, msg: JointState) -> None:
        with self._cond:
            self._joint_stamp = max(
                self._joint_stamp, msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            )
            self._cond.notify_all()

    def _on_plan(self, msg: String) -> None:
        self._store(msg, self._plans, '/sim/expert_keyframes')

    def _on_state(self, msg: String) -> None:
        self._store(msg, self._states, '/sim/task_state')

    def _store(self, msg: String, into: dict, topic: str) -> None:
        try:
            doc = json.loads(msg.data)
            key = doc.get('episode_id')
        except (json.JSONDecodeError, AttributeError):
            self.node.get_logger().warn(
                f'{topic}: not a JSON object; ignored', throttle_duration_sec=5.0
            )
            return
        if key is None:
            return  # e.g. an error report for somebody's bad request
        with self._cond:
            into[str(key)] = doc
            self._cond.notify_all()

    def _wait(self, store: dict, key: str, predicate, timeout: float) -> dict | None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (key in store and predicate(store[key])):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return store[key]

    def start(self, task: str, variation: int, seed: int, timeout: float = 10.0) -> dict:
        """Ask the sim for the episode and return its expert plan (JSON dict with keyframes).

        Raises TimeoutError if the sim does not answer (not running, or a bad request: the sim
        reports that on /sim/task_state and in its log).
        """
        episode_id = uuid.uuid4().hex[:12]
        request = {'task': task, 'variation': int(variation), 'seed': int(seed)}
        if self.distractor_pool:
            request['distractor_pool'] = self.distractor_pool
        if self.counterpart:
            request['counterpart'] = True
        self.episode_pub.publish(String(data=json.dumps({**request, 'episode_id': episode_id})))
        plan = self._wait(self._plans, episode_id, lambda _: True, timeout)
        if plan is None:
            raise TimeoutError(
                f'no /sim/expert_keyframes for {task} variation {variation} seed '
                f'{seed} within {timeout} s'
            )
        # The build teleports the arm home. Wait until the robot state shows it (joint states
        # stamped SETTLE after the build), as an operator would: a keyframe planned from the
        # state before the jump starts from the wrong place, and the controller holds.
        built = self._wait(self._states, episode_id, lambda s: 'sim_time' in s, timeout)
        if built is not None:
            deadline = time.monotonic() + timeout
            with self._cond:
                # 'stamp' is on the joint states' clock also in real time ('sim_time' is not).
                settled = float(built.get('stamp', built['sim_time'])) + SETTLE
                while self._joint_stamp < settled:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        return plan

    def run(
        self,
        task: str,
        variation: int,
        seed: int,
        keyframe_timeout: float = 30.0,
        success_timeout: float = 2.0,
        approach_noise: float = 0.0,
    ) -> ExpertEpisode:
        """Start the episode, execute every expert keyframe, return the outcome.

        approach_noise > 0 (m) shifts the free-space approach keyframes by a random offset drawn
        from the seed (expert_noise.perturb_approach); the shifts are in the result. Stops at
        the first keyframe that is not SUCCEEDED. success comes from /sim/task_state.
        """
        plan = self.start(task, variation, seed)
        result = ExpertEpisode(task, variation, seed, plan['episode_id'], plan['instruction'])
        keyframes, result.approach_shifts = perturb_approach(
            plan['keyframes'], approach_noise, approach_rng(seed)
        )
        for index, kf in enumerate(keyframes):
            key = self.keyframes.send(
                KeyframeGoal(
                    kf['position'], kf['quaternion'], kf['gripper_open'], kf['ignore_collisions']
                )
            )
            status = self.keyframes.wait(key, keyframe_timeout)
            result.statuses.append(status)
            if status != 'SUCCEEDED':
                self.node.get_logger().warn(
                    f'{task} v{variation} s{seed}: keyframe {index} '
                    f'({kf.get("label", "")}) {status}'
                )
                break
            self.event_pub.publish(
                String(
                    data=keyframe_event(
                        index,
                        source='expert',
                        note=kf.get('label', ''),
                        stamp=key,
                        episode_id=result.episode_id,
                        time=self.node.get_clock().now().seconds_nanoseconds(),
                    )
                )
            )
        state = self._wait(
            self._states, result.episode_id, lambda s: s.get('success'), success_timeout
        )
        result.success = state is not None
        with self._cond:
            result.last_state = dict(self._states.get(result.episode_id, {}))
        return result

    def task_fields(self, episode_id: str) -> dict | None:
        """Return the task's own fields of the episode's newest /sim/task_state (None: none came).

        E.g. push_buttons `{'pressed': ['orange']}` (colours in press order), open_drawer
        `{'openings': [...]}` (m): what the task looked like, which says how an episode failed.
        The bookkeeping (task, seed, success, sim_time, ...) is left out.
        """
        with self._cond:
            doc = self._states.get(str(episode_id))
        if doc is None:
            return None
        return {k: v for k, v in doc.items() if k not in TASK_STATE_BOOKKEEPING}
