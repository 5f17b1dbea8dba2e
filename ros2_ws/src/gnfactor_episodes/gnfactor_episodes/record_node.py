"""`record`: the episode recorder. One rosbag2 (MCAP) bag per episode, from raw CDR bytes.

Services /recorder/start, /recorder/stop, /recorder/discard (std_srvs/Trigger); episode metadata
from /recorder/metadata (std_msgs/String JSON, transient local); status on /diagnostics.
Subscriptions are raw (bytes as received, never deserialised); callbacks only queue the bytes,
a writer thread in `episode_bag.EpisodeWriter` writes them. See docs/interfaces.md, "Recorder".
"""

from __future__ import annotations

import importlib
import json
import threading
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.contract import (
    DIAGNOSTICS,
    RECORDER_DISCARD,
    RECORDER_METADATA,
    RECORDER_START,
    RECORDER_STOP,
)
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import Param, declare_parameters
from gnfactor_common.qos import LATCHED
from gnfactor_common.throttle import ThrottledLogger

from . import episode_bag as eb
from .topics import CAMERA_INFO_TOPIC, INSTRUCTION_TOPIC, topic_type_entries


def _message_class(msgtype: str):
    """Return the rclpy message class of 'pkg/msg/Type'."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


#: `record`'s parameters (config/record.yaml): only output_dir may change at run time.
RECORD_PARAMETERS = {
    'output_dir': Param(
        '~/gnfactor_episodes',
        'directory that receives one episode_<UTC>_<n> bag '
        'per episode (created if missing; may be changed at run time, it applies '
        'from the next episode)',
        read_only=False,
    ),
    'topics': (list(eb.DEFAULT_TOPIC_TYPES), 'topics recorded'),
    'extra_topics': (
        [''],
        'more topics recorded (types discovered from the graph when not in topic_types)',
    ),
    'topic_types': (
        topic_type_entries(eb.DEFAULT_TOPIC_TYPES),
        "known types, 'topic=pkg/msg/Type'; others are discovered from the graph",
    ),
    'transient_local_topics': (
        list(eb.DEFAULT_TRANSIENT_LOCAL),
        'latched topics: subscribed transient local, their last message is '
        'written at each episode start',
    ),
    'best_effort_topics': (
        [''],
        'topics subscribed best effort (also chosen automatically when a publisher is best effort)',
    ),
    'queue_depth': (100, 'subscription history depth (reliable keep-last)'),
    'compression': ('none', "'none' or 'zstd' (MCAP chunk compression)"),
    'chunk_period': (
        1.0,
        'longest time between MCAP chunk writes, s (data lost by a SIGKILL is at most this)',
    ),
    'min_free_bytes': (
        512 << 20,
        'the episode stops (incomplete) when the disk has less free space, bytes',
    ),
    'max_queue_bytes': (
        1 << 30,
        'received-but-unwritten bytes allowed before messages are dropped (and counted)',
    ),
    'robot_model': ('xarm6', "metadata robot_model default ('xarm7' for an xArm7)"),
    'camera_calibration_file': (
        '',
        'camera extrinsics YAML (interfaces.md) stored in the metadata camera_calibration',
    ),
    'recover_on_start': (True, 'recover unclosed bags in output_dir at start'),
    'discovery_period': (1.0, 'how often missing topic types are looked up, s'),
}


class RecordNode(Node):
    """Subscribes to the recorded topics and runs one EpisodeWriter per episode."""

    def __init__(self) -> None:
        super().__init__('record')
        p = declare_parameters(self, RECORD_PARAMETERS)
        self.output_dir = Path(p['output_dir']).expanduser()
        topics = list(p['topics'])
        topics += [t for t in p['extra_topics'] if t]
        self.topics = list(dict.fromkeys(topics))
        types = p['topic_types']
        self.types: dict[str, str] = {}
        for entry in types:
            topic, sep, msgtype = entry.partition('=')
            if not sep or msgtype.count('/') != 2:
                self.get_logger().error(
                    f"parameter topic_types: {entry!r} is not 'topic=pkg/msg/Type'; ignored"
                )
                continue
            self.types[topic.strip()] = msgtype.strip()
        self.transient_local = set(p['transient_local_topics'])
        self.best_effort = set(p['best_effort_topics'])
        self.depth = p['queue_depth']
        self.compression = p['compression']
        self.chunk_period = p['chunk_period']
        self.min_free_bytes = p['min_free_bytes']
        self.max_queue_bytes = p['max_queue_bytes']
        self.robot_model = p['robot_model']
        self.calibration_file = p['camera_calibration_file']
        recover = p['recover_on_start']
        period = p['discovery_period']

        self._lock = threading.Lock()
        self._writer: eb.EpisodeWriter | None = None
        self._last_result: eb.EpisodeResult | None = None
        self._latched: dict[str, bytes] = {}
        self._camera_info: bytes | None = None
        self._pending_metadata: dict[str, Any] = {}
        self._subs: dict[str, Any] = {}
        self._qos_of: dict[str, Any] = {}
        self._recover = recover
        self._episode_keys: set[str] = set()  # metadata keys of the running episode
        self.metadata_refused = 0
        # Last line of defence: an exception that escaped the specific checks below is logged
        # with the topic or service and the node keeps running (a service still answers).
        self.guard = CallbackGuard(self.get_logger().error)
        # One line per problem per period, with a count of the lines held back: refused input
        # (metadata) and queue drops are warnings every 5 s at most (`log`, level 'warn'); topics
        # that cannot be recorded (unknown type, no message class) are errors every 30 s
        # (`slow_log`, level 'error' at each call).
        self.log = ThrottledLogger(self.get_logger(), 5.0)
        self.slow_log = ThrottledLogger(self.get_logger(), 30.0)

        # A bad output_dir does not stop the node: every /recorder/start checks it again and
        # refuses with the reason, so fixing the path (or setting output_dir) needs no restart.
        self.output_dir_error = self._check_output_dir()
        g = self.guard
        self.create_service(Trigger, RECORDER_START, g.wrap_service(RECORDER_START, self._on_start))
        self.create_service(Trigger, RECORDER_STOP, g.wrap_service(RECORDER_STOP, self._on_stop))
        self.create_service(
            Trigger, RECORDER_DISCARD, g.wrap_service(RECORDER_DISCARD, self._on_discard)
        )
        self.create_subscription(
            String, RECORDER_METADATA, g.wrap(RECORDER_METADATA, self._on_metadata), LATCHED
        )
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.create_timer(1.0, g.wrap('diagnostics timer', self._publish_diagnostics))
        self._discover()
        self.create_timer(period, g.wrap('topic discovery timer', self._discover))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f'recording {len(self.topics)} topics into {self.output_dir}')

    def _check_output_dir(self) -> str:
        """'' when output_dir can take bags (created if missing), else why not (logged)."""
        try:
            eb.check_output_dir(self.output_dir)
        except eb.EpisodeError as err:
            self.get_logger().error(
                f'parameter output_dir: {err}; /recorder/start refuses until '
                f'it is fixed (checked again at each start, no restart needed)'
            )
            return str(err)
        if self._recover:
            self._recover_unclosed()
        return ''

    def _on_set_parameters(self, params) -> SetParametersResult:
        """output_dir may change at run time (from the next episode); other parameters may not."""
        for param in params:
            if param.name == 'use_sim_time':
                continue  # rclpy's own
            if param.name != 'output_dir':
                return SetParametersResult(
                    successful=False,
                    reason=f'{param.name} is read only '
                    f'while the recorder runs (restart to change it)',
                )
            if not isinstance(param.value, str) or not param.value.strip():
                return SetParametersResult(
                    successful=False, reason='output_dir must be a non-empty string'
                )
        for param in (p for p in params if p.name == 'output_dir'):
            with self._lock:
                self.output_dir = Path(param.value).expanduser()
            self.get_logger().info(f'output_dir is now {self.output_dir} (from the next episode)')
            self.output_dir_error = self._check_output_dir()
        return SetParametersResult(successful=True)

    # -- subscriptions ----------------------------------------------------------------------
    def _discover(self) -> None:
        """Subscribe to every topic whose type is known (parameter) or now seen in the graph."""
        missing = [t for t in self.topics if t not in self._subs]
        if not missing:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in missing:
            msgtype = self.types.get(topic) or next(iter(graph.get(topic, [])), None)
            if msgtype is None:
                continue
            if not eb.is_known_type(msgtype):
                self.slow_log.log(
                    topic,
                    f'topic {topic}: type {msgtype} is not in the Jazzy '
                    f'typestore, cannot record it',
                    'error',
                )
                continue
            self._subscribe(topic, msgtype)

    def _subscribe(self, topic: str, msgtype: str) -> None:
        best_effort = topic in self.best_effort or any(
            i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
            for i in self.get_publishers_info_by_topic(topic)
        )
        latched = topic in self.transient_local
        qos = QoSProfile(
            depth=1 if latched else self.depth,
            reliability=(
                ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
            ),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE),
        )
        try:
            cls = _message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            self.slow_log.log(
                topic,
                f'topic {topic}: no Python message class for {msgtype} ({err}); not recorded',
                'error',
            )
            return
        self.types[topic] = msgtype
        self._qos_of[topic] = eb.qos_profile(latched, best_effort, qos.depth)
        self._subs[topic] = self.create_subscription(
            cls,
            topic,
            self.guard.wrap(topic, lambda data, t=topic: self._on_message(t, data)),
            qos,
            raw=True,
        )
        with self._lock:
            if self._writer is not None and self._writer.active:
                self._writer.add_topic(topic, msgtype, self._qos_of[topic])
        self.get_logger().info(
            f'subscribed {topic} [{msgtype}]'
            f'{" best effort" if best_effort else ""}'
            f'{" transient local" if latched else ""}'
        )

    def _on_message(self, topic: str, data: bytes) -> None:
        t_ns = self.get_clock().now().nanoseconds  # recording time = receive time
        if topic in self.transient_local:
            self._latched[topic] = data
        elif topic == CAMERA_INFO_TOPIC:
            self._camera_info = data
        writer = self._writer
        if writer is not None and writer.active and not writer.put(topic, t_ns, data):
            if writer.active:
                self.log.log(
                    'queue',
                    f'recorder queue over max_queue_bytes: dropped a message on '
                    f'{topic} (counted in the episode metadata)',
                )

    def _on_metadata(self, msg: String) -> None:
        try:
            values = eb.parse_metadata(msg.data, '/recorder/metadata')
        except ValueError as err:
            self.metadata_refused += 1
            self.log.log(f'metadata {getattr(err, "kind", "")}', f'{err}; ignored')
            return
        with self._lock:
            if self._writer is not None and self._writer.active:
                keys = self._episode_keys | set(values)
                if len(keys) > eb.MAX_METADATA_KEYS:
                    self.metadata_refused += 1
                    self.log.log(
                        'metadata episode keys',
                        f'/recorder/metadata: the episode would '
                        f'have {len(keys)} metadata keys, more than '
                        f'{eb.MAX_METADATA_KEYS}; ignored',
                    )
                    return
                self._episode_keys = keys
                self._writer.update_metadata(values)
            else:
                # The setup of the next episode: replaces (does not merge with) older setups.
                self._pending_metadata = values

    # -- episodes ---------------------------------------------------------------------------
    def _recover_unclosed(self) -> None:
        try:
            bags = eb.unclosed_bags(self.output_dir)
        except OSError as err:
            self.get_logger().error(f'cannot look for unclosed bags in {self.output_dir}: {err}')
            return
        for bag in bags:
            try:
                eb.recover_bag(bag)
                self.get_logger().warning(f'recovered unclosed bag {bag} (marked incomplete)')
            except (eb.EpisodeError, OSError) as err:
                self.get_logger().error(f'cannot recover unclosed bag {bag}: {err}')

    def _base_metadata(self) -> dict[str, Any]:
        meta: dict[str, Any] = {'robot_model': self.robot_model, 'operator_note': ''}
        if self.calibration_file:
            try:
                meta['camera_calibration'] = {
                    'extrinsics': yaml.safe_load(Path(self.calibration_file).read_text())
                }
            except (OSError, yaml.YAMLError) as err:
                self.get_logger().error(
                    f'parameter camera_calibration_file: cannot read {self.calibration_file}: {err}'
                )
        meta.update(self._pending_metadata)
        return meta

    def _fill_from_topics(self, meta: dict[str, Any]) -> dict[str, Any]:
        """Values the topics carry but the metadata message left out (instruction, intrinsics)."""
        extra: dict[str, Any] = {}
        if not meta.get('instruction') and INSTRUCTION_TOPIC in self._latched:
            try:
                text = eb.string_from_cdr(self._latched[INSTRUCTION_TOPIC])
            except Exception as err:  # a bad message must not lose the episode
                self.get_logger().error(f'{INSTRUCTION_TOPIC}: cannot read the instruction: {err}')
                text = ''
            if len(text) > eb.MAX_METADATA_STRING:
                self.get_logger().error(
                    f'{INSTRUCTION_TOPIC}: the instruction has {len(text)} characters, more than '
                    f'{eb.MAX_METADATA_STRING}: left out of the metadata (the bag holds it)'
                )
            elif text:
                extra['instruction'] = text
        calib = meta.get('camera_calibration')
        if self._camera_info is not None and (
            not isinstance(calib, dict) or 'intrinsics' not in calib
        ):
            try:
                intr = eb.camera_intrinsics_from_cdr(self._camera_info)
                extra['camera_calibration'] = {
                    **(calib if isinstance(calib, dict) else {}),
                    'intrinsics': intr,
                }
            except Exception as err:  # a bad CameraInfo must not lose the episode
                self.get_logger().error(
                    f'{CAMERA_INFO_TOPIC}: cannot read intrinsics: {err}; '
                    f'left out of the metadata (the bag holds the message)'
                )
        return extra

    def _on_start(self, request, response):
        with self._lock:
            if self._writer is not None and self._writer.active:
                response.success, response.message = False, f'already recording {self._writer.path}'
                return response
            try:
                # Checked at every start: a path fixed since the last refusal works now.
                eb.check_output_dir(self.output_dir)
                if self.output_dir_error and self._recover:
                    self._recover_unclosed()
                self.output_dir_error = ''
                writer = eb.EpisodeWriter(
                    eb.new_episode_path(self.output_dir),
                    compression=self.compression,
                    chunk_period=self.chunk_period,
                    min_free_bytes=self.min_free_bytes,
                    max_queue_bytes=self.max_queue_bytes,
                    metadata=self._base_metadata(),
                    on_finished=self._on_finished,
                )
                start_ns = self.get_clock().now().nanoseconds
                topics = {t: (self.types[t], self._qos_of[t]) for t in self._subs}
                writer.start(topics, start_ns=start_ns)
            except (eb.EpisodeError, OSError, ValueError) as err:
                if isinstance(err, eb.EpisodeError) and str(err).startswith('output_dir'):
                    self.output_dir_error = str(err)
                text = (
                    str(err)
                    if isinstance(err, eb.EpisodeError)
                    else f'cannot start an episode in {self.output_dir}: {err}'
                )
                self.get_logger().error(f'/recorder/start refused: {text}')
                response.success, response.message = False, text
                return response
            # Latched messages arrived before the episode: each bag starts with them.
            for topic, data in self._latched.items():
                writer.put(topic, start_ns, data)
            self._writer = writer
            self._episode_keys = set(writer.metadata)
        self.get_logger().info(f'episode started: {writer.path}')
        response.success, response.message = True, str(writer.path)
        return response

    def _end(self, discard: bool, response):
        with self._lock:
            writer = self._writer
            if writer is None or (not writer.active and writer.result is None):
                response.success, response.message = False, 'not recording'
                return response
        if writer.active:
            extra = self._fill_from_topics(writer.metadata) if not discard else {}
            if extra:
                writer.update_metadata(extra)
        try:
            result = (
                writer.discard()
                if discard
                else writer.stop(stop_ns=self.get_clock().now().nanoseconds)
            )
        except eb.EpisodeError as err:  # the writer thread did not finish in time
            self.get_logger().error(f'/recorder/{"discard" if discard else "stop"}: {err}')
            response.success, response.message = False, str(err)
            return response
        with self._lock:
            if self._writer is writer:
                self._writer = None
        # An episode that ended incomplete (e.g. full disk) answers success=false, reason inside.
        response.success = result.discarded if discard else result.complete
        response.message = json.dumps(result.as_dict())
        return response

    def _on_stop(self, request, response):
        return self._end(False, response)

    def _on_discard(self, request, response):
        return self._end(True, response)

    def _on_finished(self, result: eb.EpisodeResult) -> None:
        """Writer thread: the episode ended (stop, discard, or a failure such as a full disk)."""
        self._last_result = result
        if result.discarded:
            self.get_logger().info(f'episode discarded: {result.path} deleted')
        elif result.complete:
            n = sum(c['written'] for c in result.counts.values())
            self.get_logger().info(f'episode saved: {result.path} ({n} messages)')
        else:
            self.get_logger().error(f'episode {result.path} ended INCOMPLETE: {result.reason}')

    def shutdown(self) -> None:
        """Close a running episode (incomplete: the recorder went down mid-episode)."""
        writer = self._writer
        if writer is not None and writer.active:
            writer.update_metadata(self._fill_from_topics(writer.metadata))
            writer.stop(
                reason='recorder shut down during the episode',
                stop_ns=self.get_clock().now().nanoseconds,
            )

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        writer = self._writer
        status = DiagnosticStatus(name='recorder: episode', hardware_id='recorder')
        values = {
            'output_dir': str(self.output_dir),
            'subscribed': str(len(self._subs)),
            'output_dir_error': self.output_dir_error or 'none',
            'metadata_keys': str(
                len(self._episode_keys)
                if writer is not None and writer.active
                else len(self._pending_metadata)
            ),
            'metadata_refused': str(self.metadata_refused),
            'callback_errors': str(self.guard.total),
        }
        if writer is not None and writer.active:
            dropped = sum(s.dropped for s in writer.stats.values())
            status.level = DiagnosticStatus.WARN if dropped else DiagnosticStatus.OK
            status.message = f'recording {writer.path.name}'
            values.update(
                path=str(writer.path),
                queued_bytes=str(writer.queued_bytes),
                bytes_written=str(writer.bytes_written),
            )
            for topic, s in sorted(writer.stats.items()):
                values[topic] = f'received {s.received} written {s.written} dropped {s.dropped}'
        else:
            last = self._last_result
            status.level = (
                DiagnosticStatus.ERROR
                if last and not last.complete and not last.discarded
                else DiagnosticStatus.OK
            )
            status.message = (
                'idle'
                if last is None
                else (
                    f'idle; last episode {last.path.name}: '
                    f'{"discarded" if last.discarded else "complete" if last.complete else "INCOMPLETE: " + last.reason}'  # noqa: E501
                )
            )
            if self.output_dir_error:
                status.level = DiagnosticStatus.ERROR
                status.message = f'{status.message}; cannot record: {self.output_dir_error}'
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args=None) -> int:
    """Entry point of `ros2 run gnfactor_episodes record`; exits 1 when it cannot start."""
    return run_node(RecordNode, 'record', args)
