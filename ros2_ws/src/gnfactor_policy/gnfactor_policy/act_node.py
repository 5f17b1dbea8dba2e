"""`act`: the GNFactor policy node. Voxel clouds + instruction + gripper state -> keyframes.

Thin node: parameters, QoS, message conversion, one worker thread for inference. The model
work is `policy_runner.PolicyRunner`, the keyframe loop `policy_runner.EpisodeLoop`
(docs/interfaces.md, "Policy node (`act`)").
"""

from __future__ import annotations

import json
import sys
import threading
import time

from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Bool, ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.contract import (
    BASE_FRAME,
    DIAGNOSTICS,
    ESTOP,
    GRIPPER_JOINT,
    INSTRUCTION,
    JOINT_STATES,
    KEYFRAME_BUDGET,
    KEYFRAME_GRIPPER,
    KEYFRAME_POSE,
    KEYFRAME_STATUS,
    POLICY_EPISODE,
    POLICY_MARKERS,
    VOXELS,
)
from gnfactor_common.node_main import StartupError, run_node
from gnfactor_common.parameters import Entry, Param, check_ranges, declare_parameters
from gnfactor_common.qos import LATCHED, event_history, reliable
from gnfactor_common.stamps import stamp_ns
from gnfactor_common.throttle import ThrottledLogger, problem_key
from gnfactor_perception.reporting import ERROR, OK, WARN

from .card import TrainedInstructions
from .card import summary as card_summary
from .policy_runner import (
    EpisodeEvent,
    EpisodeLoop,
    Job,
    Phase,
    PolicyRunner,
    Prediction,
    axes_segments,
    drive_joint_from_joint_state,
    in_scene,
    probability_colours,
    voxelizer_mismatch,
)

FRAME_ID = BASE_FRAME

PARAMETERS: dict[str, Entry] = {
    'checkpoint': (
        '',
        'REQUIRED: checkpoint directory (model.safetensors, config.yaml, manifest.json)',
    ),
    'scene_bounds': (
        [0.2, -0.5, 0.0, 1.2, 0.5, 1.0],
        "the voxelizer's [xmin, ymin, zmin, xmax, ymax, zmax] (m, link_base); must be "
        "the checkpoint's",
    ),
    'grid_size': (100, "the voxelizer's cells per axis; must be the checkpoint's"),
    'device': ('cpu', "torch device: 'cpu', 'cuda' or 'cuda:N'"),
    'precision': (
        'auto',
        "'auto' (bf16 where the CPU or GPU runs it natively, else fp32), 'fp32', 'bf16' "
        "(autocast) or 'fp16' (CUDA only)",
    ),
    'num_threads': (0, 'torch CPU threads for inference (0 = torch default)'),
    'keyframe_budget': Param(
        KEYFRAME_BUDGET,
        'keyframes per episode before it ends with reason budget; may be set at run time '
        "(from the next episode; evaluate sets each task's own)",
        read_only=False,
    ),
    'top_k': (20, 'translation cells shown on /gnfactor/policy/markers'),
    'translation_refinement': (
        2,
        'cells around the translation argmax averaged by probability for a '
        'sub-cell position (0 = the argmax cell centre)',
    ),
    'max_joint_state_age': (0.5, 'newest /joint_states must be younger than this to act (s)'),
    'status_timeout': (
        60.0,
        'no SUCCEEDED/ABORTED for a keyframe within this ends the episode (s)',
    ),
    'resend_period': (
        1.0,
        'a keyframe that got no status at all within this is published again, same '
        'stamp (s; 0 = never)',
    ),
    'wait_warning': (2.0, 'log that the node is waiting for input after this long (s)'),
    'instruction_cache_size': (
        64,
        'encoded instructions kept (least recently used dropped first; 118 KB each with MiniLM)',
    ),
    'max_instruction_length': (
        512,
        'longest /gnfactor/instruction accepted, characters (a longer one is '
        'refused; the tokenizer keeps the first language.tokens (77) tokens)',
    ),
    'instruction': (
        '',
        'start an episode with this instruction once the node is ready, as if it came on '
        "/gnfactor/instruction ('' = wait for that topic; robot.launch.py's instruction:=)",
    ),
    'refuse_unknown_instructions': (
        False,
        "refuse (no motion) an instruction that is not among the checkpoint card's trained "
        'ones; false: warn and act on it. True needs a checkpoint with a card.json',
    ),
    'voxel_topic': (VOXELS, 'sensor_msgs/PointCloud2 from the voxelizer'),
    'warmup': (True, 'run one forward on an empty grid at start-up (keeps set-up off keyframe 0)'),
    'diagnostics_period': (1.0, 'seconds between /diagnostics messages'),
    'log_throttle': (5.0, 'seconds between repeated log lines of one problem'),
    'debug_inference_delay': (
        0.0,
        'TEST ONLY: extra seconds added to every inference (to test '
        'estop during inference); leave 0',
    ),
}


class ActNode(Node):
    """Runs the keyframe loop; inference on a worker thread so callbacks (estop) stay live."""

    def __init__(self) -> None:
        super().__init__('act')
        self._configure()

    def _configure(self) -> None:
        p = declare_parameters(self, PARAMETERS)
        # At once: the parameter services answer from here, while the model still loads.
        self.add_on_set_parameters_callback(self._on_set_parameters)
        check_ranges(
            p,
            (
                ('keyframe_budget', p['keyframe_budget'] >= 1),
                ('top_k', p['top_k'] >= 1),
                ('translation_refinement', p['translation_refinement'] >= 0),
                ('max_joint_state_age', p['max_joint_state_age'] > 0),
                ('status_timeout', p['status_timeout'] > 0),
                ('resend_period', p['resend_period'] >= 0),
                ('instruction_cache_size', p['instruction_cache_size'] >= 1),
                ('max_instruction_length', p['max_instruction_length'] >= 1),
                ('diagnostics_period', p['diagnostics_period'] > 0),
                ('num_threads', p['num_threads'] >= 0),
                ('debug_inference_delay', p['debug_inference_delay'] >= 0),
            ),
        )
        if p['num_threads']:
            import torch

            torch.set_num_threads(int(p['num_threads']))
        try:
            self.runner = PolicyRunner.from_checkpoint(
                p['checkpoint'],
                list(p['scene_bounds']),
                int(p['grid_size']),
                p['device'],
                p['precision'],
                int(p['top_k']),
                refine_radius=int(p['translation_refinement']),
                instruction_cache_size=int(p['instruction_cache_size']),
            )
        except (FileNotFoundError, ValueError, ImportError) as exc:
            raise StartupError(str(exc)) from None
        self.params = p
        requested, p['precision'] = p['precision'], self.runner.precision  # 'auto' resolved
        card = self.runner.card
        if card is None and p['refuse_unknown_instructions']:
            raise StartupError(
                f'refuse_unknown_instructions is true but checkpoint {p["checkpoint"]} has no '
                f'card.json: its trained instructions are unknown (docs/model.md, "Model cards")'
            )
        self.trained = TrainedInstructions(card.instructions()) if card is not None else None
        self.loop = EpisodeLoop(
            int(p['keyframe_budget']),
            int(p['max_joint_state_age'] * 1e9),
            int(p['status_timeout'] * 1e9),
            int(p['resend_period'] * 1e9),
            max_instruction_length=int(p['max_instruction_length']),
            trained=self.trained,
            refuse_unknown=bool(p['refuse_unknown_instructions']),
        )
        self.instruction_check: dict = {}  # the last instruction's 'trained' / 'nearest_trained'
        self.sent_keyframe: tuple[JointState, PoseStamped] | None = None
        self.lock = threading.Condition()
        self.log = ThrottledLogger(self.get_logger(), p['log_throttle'])
        self.voxelizer_error: str | None = None
        self.cloud_wall: dict[int, float] = {}  # cloud stamp (ns) -> its arrival, monotonic s
        self.status_wall: float | None = None  # monotonic s of the last keyframe's final status
        self.stats = {
            'clouds_in': 0,
            'clouds_refused': 0,
            'dropped_results': 0,
            'resends': 0,
            'inference_ms': [],
            'latency_ms': [],
            'observation_age_ms': None,
            'last_error': '',
            'joint_states_refused': 0,
            'instructions_refused': 0,
            'untrained_instructions': 0,
        }
        # Last line of defence behind the checks in each callback: an unforeseen exception is logged
        # with the topic and the node keeps running.
        self.guard = CallbackGuard(self.get_logger().error, p['log_throttle'])
        g = self.guard.wrap
        self.wait_since: float | None = None

        self.pose_pub = self.create_publisher(PoseStamped, KEYFRAME_POSE, reliable())
        self.gripper_pub = self.create_publisher(JointState, KEYFRAME_GRIPPER, reliable())
        self.marker_pub = self.create_publisher(MarkerArray, POLICY_MARKERS, reliable())
        # Transient local: a reader matched after an episode's first events still gets them.
        self.episode_pub = self.create_publisher(String, POLICY_EPISODE, event_history())
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.create_subscription(String, INSTRUCTION, g(INSTRUCTION, self._on_instruction), LATCHED)
        self.create_subscription(Bool, ESTOP, g(ESTOP, self._on_estop), LATCHED)
        self.create_subscription(
            PointCloud2, p['voxel_topic'], g(p['voxel_topic'], self._on_cloud), reliable(depth=2)
        )
        self.create_subscription(
            JointState, JOINT_STATES, g(JOINT_STATES, self._on_joints), reliable()
        )
        self.create_subscription(
            GoalStatus, KEYFRAME_STATUS, g(KEYFRAME_STATUS, self._on_status), reliable()
        )
        self.create_subscription(
            DiagnosticArray, DIAGNOSTICS, g(DIAGNOSTICS, self._on_diagnostics), 10
        )
        self.create_timer(
            p['diagnostics_period'], g('diagnostics timer', self._publish_diagnostics)
        )
        self.create_timer(0.1, g('loop timer', self._tick))

        if p['warmup']:
            self.get_logger().info(f'warm-up forward took {self.runner.warm_up():.2f} s')
        self._running = True
        self.worker = threading.Thread(target=self._work, name='act-inference', daemon=True)
        self.worker.start()
        cfg = self.runner.cfg
        self.get_logger().info(
            f'policy {cfg.name} from {p["checkpoint"]} on {p["device"]} ({p["precision"]}'
            f'{", auto" if requested == "auto" else ""}), grid '
            f'{cfg.model.grid_size}^3 in {list(cfg.model.scene_bounds)}, '
            f'budget {p["keyframe_budget"]} '
            f'keyframes, language {self.runner.encoder.name}'
        )
        if card is not None:
            self.get_logger().info(f'model card: {card_summary(card)}')
        else:
            self.get_logger().warn(
                f'checkpoint {p["checkpoint"]} has no model card (card.json): its trained tasks '
                f'and instructions are unknown, so instructions are not checked against them'
            )
        if p['instruction'].strip():
            self.get_logger().info(
                f'start-up instruction {p["instruction"]!r} (parameter instruction)'
            )
            self._on_instruction(String(data=p['instruction']))

    # -- helpers ----------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _emit(self, events) -> None:
        for ev in events:
            text = json.dumps(ev.data)
            self.episode_pub.publish(String(data=text))
            self.get_logger().info(f'episode: {text}')

    # -- callbacks ----------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Take a new keyframe_budget, from the next episode (rclpy refuses the read-only rest)."""
        # Both are made while the checkpoint loads (the lock after the loop): until then, refuse.
        loop, lock = getattr(self, 'loop', None), getattr(self, 'lock', None)
        for param in (p for p in params if p.name == 'keyframe_budget'):
            if loop is None or lock is None:
                return SetParametersResult(
                    successful=False, reason='act is still starting (loading its checkpoint)'
                )
            if not isinstance(param.value, int) or isinstance(param.value, bool) or param.value < 1:
                return SetParametersResult(
                    successful=False,
                    reason=f'keyframe_budget must be an integer >= 1, got {param.value!r}',
                )
        for param in (p for p in params if p.name == 'keyframe_budget'):
            with lock:
                loop.budget = int(param.value)
                self.params['keyframe_budget'] = int(param.value)
            self.get_logger().info(
                f'keyframe_budget is now {param.value} keyframes (from the next episode)'
            )
        return SetParametersResult(successful=True)

    def _on_instruction(self, msg: String) -> None:
        with self.lock:
            events = self.loop.start(msg.data.strip(), self._now_ns())
            self.wait_since = time.monotonic()
            self.lock.notify_all()
        for ev in events:
            kind = ev.data.get('event')
            if kind in ('started', 'refused') and 'trained' in ev.data:
                self.instruction_check = {
                    'instruction': ev.data['instruction'],
                    'trained': ev.data['trained'],
                    'nearest_trained': ev.data.get('nearest_trained', []),
                }
                if not ev.data['trained']:
                    self.stats['untrained_instructions'] += 1
            if kind == 'refused':
                self.stats['instructions_refused'] += 1
                self.get_logger().warn(f'/gnfactor/instruction refused: {ev.data["reason"]}')
            elif kind == 'started' and ev.data.get('trained') is False:
                nearest = '; '.join(repr(i) for i in ev.data['nearest_trained'])
                self.get_logger().warn(
                    f'instruction {ev.data["instruction"]!r} is not one the checkpoint was '
                    f'trained on (nearest trained: {nearest}); acting on it anyway '
                    f'(refuse_unknown_instructions: false)'
                )
        self._emit(events)

    def _on_estop(self, msg: Bool) -> None:
        with self.lock:
            was_inferring = self.loop.phase is Phase.INFERRING
            events = self.loop.set_estop(msg.data, self._now_ns())
            self.lock.notify_all()
        if msg.data:
            self.get_logger().warn(
                'estop: episode ended'
                + (', the inference in flight will be dropped' if was_inferring else '')
            )
        self._emit(events)

    def _on_joints(self, msg: JointState) -> None:
        try:
            drive_joint = drive_joint_from_joint_state(
                msg.name, msg.position, self.runner.cfg, GRIPPER_JOINT
            )
        except ValueError as exc:
            # Refused: the last good value stays, and goes stale after max_joint_state_age.
            self.stats['joint_states_refused'] += 1
            self.stats['last_error'] = f'/joint_states: {exc}'
            self.log.log(
                f'joints {getattr(exc, "kind", "")}',
                f'/joint_states refused: {exc}; not used as proprio',
            )
            return
        with self.lock:
            self.loop.on_joint_state(drive_joint, self._now_ns())
            self.lock.notify_all()

    def _on_cloud(self, msg: PointCloud2) -> None:
        self.stats['clouds_in'] += 1
        with self.lock:
            if not self.loop.wants_observation():
                return
            mismatch = self.voxelizer_error
        topic = self.params['voxel_topic']
        if mismatch:
            self.stats['clouds_refused'] += 1
            self.log.log(
                'mismatch', f'{topic}: cloud refused: {mismatch}; acting on nothing', 'error'
            )
            return
        cloud_ns = stamp_ns(msg.header.stamp)
        try:
            problem = self.loop.cloud_stamp_problem(cloud_ns, self._now_ns())
            if problem:
                raise ValueError(problem)
            sparse = self.runner.decode_cloud(msg)
        except ValueError as exc:
            self.stats['clouds_refused'] += 1
            self.stats['last_error'] = f'{topic}: {exc}'
            self.log.log(
                f'cloud {problem_key(str(exc))}', f'{topic}: cloud refused: {exc}', 'error'
            )
            return
        with self.lock:
            self.loop.on_observation(sparse, cloud_ns)
            # Wall-clock arrival of the clouds in use (the ROS clock may be sim time running
            # faster than real time): the latency a user can feel is measured from here.
            self.cloud_wall[cloud_ns] = time.monotonic()
            while len(self.cloud_wall) > 8:
                del self.cloud_wall[next(iter(self.cloud_wall))]
            self.lock.notify_all()

    def _on_status(self, msg: GoalStatus) -> None:
        with self.lock:
            events = self.loop.on_status(
                (msg.goal_info.stamp.sec, msg.goal_info.stamp.nanosec), msg.status, self._now_ns()
            )
            if not events and self.loop.phase is Phase.WAIT_OBSERVATION:
                self.wait_since = self.status_wall = time.monotonic()
            self.lock.notify_all()
        self._emit(events)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if not status.name.startswith('voxelizer'):
                continue
            error = voxelizer_mismatch({kv.key: kv.value for kv in status.values}, self.runner.spec)
            if error and error != self.voxelizer_error:
                self.get_logger().error(
                    f'/diagnostics "{status.name}": {error}; refusing its clouds'
                )
            elif not error and self.voxelizer_error:
                self.get_logger().info(f'/diagnostics "{status.name}": bounds and grid match again')
            self.voxelizer_error = error

    def _tick(self) -> None:
        """Status timeouts, and saying what the loop waits for when it waits long."""
        with self.lock:
            now = self._now_ns()
            events = self.loop.check_timeouts(now)
            if self.loop.due_resend(now) and self.sent_keyframe is not None:
                # Under the lock the estop callback takes: no repeat after an estop was handled.
                self.stats['resends'] += 1
                gripper, pose = self.sent_keyframe
                self.gripper_pub.publish(gripper)
                self.pose_pub.publish(pose)
                self.get_logger().warn(
                    f'keyframe {self.loop.keyframe_index}: no status from the motion node '
                    f'{self.params["resend_period"]:.1f} s after publishing it; published again, '
                    f'same '
                    f'stamp (repeat {self.loop.resends})'
                )
            waiting = self.loop.waiting_for(now) if self.loop.wants_observation() else None
            since = self.wait_since
        self._emit(events)
        if waiting and since is not None and time.monotonic() - since > self.params['wait_warning']:
            self.log.log('waiting', f'keyframe {self.loop.keyframe_index}: waiting for {waiting}')

    # -- inference worker -------------------------------------------------------------------
    def _work(self) -> None:
        failed = None  # (episode, instruction) whose encoding failed: not tried again
        while self._running:
            with self.lock:
                job = self.loop.take_job(self._now_ns())
                instruction = self.loop.instruction if self.loop.active else ''
                episode = self.loop.episode
                if job is None and (
                    not instruction
                    or instruction in self.runner.encoder
                    or failed == (episode, instruction)
                ):
                    self.lock.wait(0.1)
                    continue
            if job is None:  # encode the new instruction before its first observation arrives
                try:
                    self.runner.instruction_features(instruction)
                except Exception as exc:  # noqa: BLE001 - the episode ends, the worker goes on
                    failed = (episode, instruction)
                    error = f'cannot encode the instruction: {exc!r}'
                    self.get_logger().error(f'episode {episode}: {error}')
                    with self.lock:
                        self.stats['last_error'] = error
                        events = (
                            self.loop.end(f'error: {error}', self._now_ns())
                            if self.loop.episode == episode and self.loop.active
                            else []
                        )
                    self._emit(events)
                continue
            self._infer(job)

    def _infer(self, job: Job) -> None:
        start_ns = self._now_ns()
        self.stats['observation_age_ms'] = (start_ns - job.cloud_stamp_ns) * 1e-6
        try:
            pred = self.runner.predict(
                job.observation,
                job.instruction,
                job.drive_joint,
                job.keyframe_index,
                job.commanded_open,
            )
            error = (
                None
                if in_scene(pred.keyframe.position, self.runner.spec)
                else f'predicted position {pred.keyframe.position.tolist()} '
                'is outside the scene bounds'
            )
        except Exception as exc:  # noqa: BLE001 - a failing forward ends the episode, not the node
            pred, error = None, f'inference failed: {exc!r}'
        delay = self.params['debug_inference_delay']
        if delay:
            time.sleep(delay)
        # Never publish into the void: a keyframe sent before the motion node has matched our
        # publishers is lost (volatile topics) and the episode would wait for its status.
        while (
            error is None
            and self._running
            and self.loop.active
            and not (
                self.pose_pub.get_subscription_count() > 0
                and self.gripper_pub.get_subscription_count() > 0
            )
        ):
            self.log.log(
                'no_motion',
                'waiting for the motion node: nothing subscribes to '
                '/gnfactor/keyframe/pose and /gnfactor/keyframe/gripper yet',
            )
            time.sleep(0.05)
        with self.lock:
            if error is not None:
                events = self.loop.failed(job, error, self._now_ns())
                self.stats['last_error'] = error
                self.get_logger().error(
                    f'keyframe {job.keyframe_index}: {error}; nothing published'
                )
            else:
                stamp = self.get_clock().now().to_msg()
                # The cancellation check and the publish happen under the lock the estop
                # callback takes: after an estop has been handled, nothing is published.
                if self.loop.issued(
                    job, (stamp.sec, stamp.nanosec), stamp_ns(stamp), pred.keyframe.gripper_open
                ):
                    self._publish_keyframe(pred, stamp)
                    latency = (stamp_ns(stamp) - job.cloud_stamp_ns) * 1e-6
                    self._record(pred.timings_ms['total'], latency)
                    arrived = self.cloud_wall.get(job.cloud_stamp_ns)
                    wall = (
                        {}
                        if arrived is None
                        else {
                            'latency_wall_ms': round((time.monotonic() - arrived) * 1e3, 2),
                            'observation_wait_wall_ms': None
                            if self.status_wall is None or job.keyframe_index == 0
                            else round((arrived - self.status_wall) * 1e3, 2),
                        }
                    )
                    events = [EpisodeEvent({**_keyframe_event(job, pred, stamp, latency), **wall})]
                else:
                    self.stats['dropped_results'] += 1
                    self.get_logger().warn(
                        f'keyframe {job.keyframe_index}: episode {job.episode} ended '
                        'during inference; result dropped, nothing published'
                    )
                    events = []
            self.wait_since = time.monotonic()
        self._emit(events)

    def _record(self, inference_ms: float, latency_ms: float) -> None:
        for key, value in (('inference_ms', inference_ms), ('latency_ms', latency_ms)):
            self.stats[key] = (self.stats[key] + [value])[-100:]

    def _publish_keyframe(self, pred: Prediction, stamp) -> None:
        kf = pred.keyframe
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, FRAME_ID
        pos, q = pose.pose.position, pose.pose.orientation
        pos.x, pos.y, pos.z = (float(v) for v in kf.position)
        q.x, q.y, q.z, q.w = (float(v) for v in kf.quaternion)
        gripper = JointState(
            name=['gripper_open', 'ignore_collisions'],
            position=[float(kf.gripper_open), float(kf.ignore_collisions)],
        )
        gripper.header.stamp = stamp
        self.gripper_pub.publish(gripper)
        self.pose_pub.publish(pose)
        self.sent_keyframe = (gripper, pose)
        self.marker_pub.publish(self._markers(pred, stamp))

    def _markers(self, pred: Prediction, stamp) -> MarkerArray:
        kf = pred.keyframe
        markers = []
        colours = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        for axis, (segment, rgb) in enumerate(
            zip(axes_segments(kf.position, kf.quaternion), colours)
        ):
            m = Marker(ns='policy_keyframe', id=axis, type=Marker.ARROW, action=Marker.ADD)
            m.header.stamp, m.header.frame_id = stamp, FRAME_ID
            m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in segment]
            m.scale.x, m.scale.y, m.scale.z = (
                0.008,
                0.016,
                0.02,
            )  # shaft, head diameters, head length
            m.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
            m.pose.orientation.w = 1.0
            m.lifetime = Duration(sec=0)
            markers.append(m)
        cells = Marker(ns='policy_translation', id=0, type=Marker.CUBE_LIST, action=Marker.ADD)
        cells.header.stamp, cells.header.frame_id = stamp, FRAME_ID
        res = self.runner.spec.resolution
        cells.scale.x, cells.scale.y, cells.scale.z = (float(v) for v in res)
        cells.pose.orientation.w = 1.0
        cells.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pred.top_positions]
        cells.colors = [
            ColorRGBA(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))
            for c in probability_colours(pred.top_probabilities)
        ]
        markers.append(cells)
        return MarkerArray(markers=markers)

    def _publish_diagnostics(self) -> None:
        with self.lock:
            loop = self.loop
            state = {
                'state': loop.phase.value,
                'episode': str(loop.episode),
                'keyframe_index': str(loop.keyframe_index),
                'keyframes issued': str(loop.issued_total),
                'keyframes resent': str(self.stats['resends']),
                'estop': str(loop.estop).lower(),
                'instruction': loop.instruction if loop.active else '',
            }
            check = dict(self.instruction_check)
        s = self.stats
        inf, lat = s['inference_ms'], s['latency_ms']
        values = dict(state)
        values.update(
            {
                'inference_ms last': f'{inf[-1]:.1f}' if inf else '',
                'inference_ms max': f'{max(inf):.1f}' if inf else '',
                'latency_ms last': f'{lat[-1]:.1f}' if lat else '',
                'observation_age_ms': ''
                if s['observation_age_ms'] is None
                else f'{s["observation_age_ms"]:.1f}',
                'clouds_in': str(s['clouds_in']),
                'clouds_refused': str(s['clouds_refused']),
                'dropped_results': str(s['dropped_results']),
                'last_error': s['last_error'],
                'checkpoint': self.params['checkpoint'],
                'config': self.runner.cfg.name,
                'device': self.params['device'],
                'precision': self.params['precision'],
                'scene_bounds': str(list(self.runner.spec.bounds)),
                'grid_size': str(self.runner.spec.grid_size),
                'instructions_cached': str(len(self.runner.encoder)),
                'instruction_cache_size': str(self.runner.encoder.max_entries),
                'instruction_cache_bytes': str(self.runner.encoder.nbytes),
                'instructions_refused': str(s['instructions_refused']),
                'joint_states_refused': str(s['joint_states_refused']),
                'callback_errors': str(self.guard.total),
                'model_card': 'yes' if self.trained is not None else 'none',
                'trained_instructions': str(len(self.trained)) if self.trained is not None else '',
                'untrained_instructions': str(s['untrained_instructions']),
                'instruction_trained': '' if not check else str(check['trained']).lower(),
                'nearest_trained_instructions': json.dumps(check.get('nearest_trained', [])),
                'refuse_unknown_instructions': str(
                    self.params['refuse_unknown_instructions']
                ).lower(),
            }
        )
        level, message = OK, state['state']
        if self.voxelizer_error:
            level, message = ERROR, self.voxelizer_error
        elif s['clouds_refused']:
            level, message = WARN, f'{state["state"]}; {s["clouds_refused"]} clouds refused'
        elif check and not check['trained']:
            level, message = (
                WARN,
                (f'{state["state"]}; instruction {check["instruction"]!r} is not a trained one'),
            )
        status = DiagnosticStatus(
            level=bytes([level]),
            name='policy: act',
            message=message,
            hardware_id=self.params['device'],
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def shutdown(self) -> None:
        """Stop the worker (it finishes the forward in flight, if any)."""
        self._running = False
        with self.lock:
            self.lock.notify_all()
        self.worker.join(timeout=5.0)


def _keyframe_event(job: Job, pred: Prediction, stamp, latency_ms: float) -> dict:
    kf = pred.keyframe
    return {
        'event': 'keyframe',
        'episode': job.episode,
        'index': job.keyframe_index,
        'stamp': [stamp.sec, stamp.nanosec],
        'position': [round(float(v), 5) for v in kf.position],
        'quaternion': [round(float(v), 6) for v in kf.quaternion],
        'gripper_open': bool(kf.gripper_open),
        'ignore_collisions': bool(kf.ignore_collisions),
        'latency_ms': round(latency_ms, 2),
        'inference_ms': round(pred.timings_ms['total'], 2),
    }


def main(args: list[str] | None = None) -> int:
    """Entry point of `ros2 run gnfactor_policy act --ros-args -p checkpoint:=DIR`.

    Exits 1 when it cannot start.
    """
    return run_node(ActNode, 'act', args)


if __name__ == '__main__':
    sys.exit(main())
