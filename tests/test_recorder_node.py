"""System tests of `ros2 run gnfactor_episodes record`.

A real recorder process, an rclpy probe publishing.

Run: . scripts/env.sh && ROS_DOMAIN_ID=43 python -m pytest tests/test_recorder_node.py -q
"""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_episodes import episode_bag as eb

from support import read_log, wait_for

RGB = '/camera/camera/color/image_raw'
DEPTH = '/camera/camera/aligned_depth_to_color/image_raw'
INFO = '/camera/camera/color/camera_info'
EVENT = '/gnfactor/episode/event'
EXTRA = '/test/recorder/extra'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@pytest.fixture(autouse=True)
def large_data_transport(monkeypatch):
    """Use the recording graph's Fast DDS profile (big shared-memory segment) in probe and nodes."""
    monkeypatch.setenv(
        'FASTRTPS_DEFAULT_PROFILES_FILE',
        str(share_path('gnfactor_bringup', 'config', 'fastdds_large_data.xml')),
    )


def recorder(out_dir, **params) -> NodeProcess:
    return NodeProcess(
        'gnfactor_episodes',
        'record',
        params_files=[share_path('gnfactor_episodes', 'config', 'record.yaml')],
        parameters={
            'output_dir': str(out_dir),
            'chunk_period': 0.2,
            'min_free_bytes': 1 << 20,
            'discovery_period': 0.2,
            **params,
        },
    )


def wait_matched(*pubs) -> None:
    """Wait until the recorder subscribed to every publisher, plus time for the reverse match.

    A reliable volatile reader misses what is sent before it has matched the writer.
    """
    for pub in pubs:
        wait_for(lambda: pub.get_subscription_count() > 0, 20.0, f'recorder on {pub.topic_name}')
    time.sleep(0.5)


def call(probe, service: str, timeout: float = 20.0) -> Trigger.Response:
    client = probe.create_client(Trigger, service)
    wait_for(client.service_is_ready, timeout, f'service {service}')
    future = client.call_async(Trigger.Request())
    wait_for(future.done, timeout, f'{service} response')
    return future.result()


class Diagnostics:
    """Keeps the recorder's last /diagnostics values."""

    def __init__(self, probe) -> None:
        self.values: dict[str, str] = {}
        probe.create_subscription(DiagnosticArray, '/diagnostics', self._cb, 10)

    def _cb(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'recorder: episode':
                self.values = {kv.key: kv.value for kv in status.values}

    def received(self, topic: str) -> int:
        value = self.values.get(topic, '')
        return int(value.split()[1]) if value.startswith('received') else -1


def image(i: int, encoding: str) -> Image:
    msg = Image(height=480, width=640, encoding=encoding)
    msg.header.stamp.sec, msg.header.frame_id = i, 'camera_color_optical_frame'
    channels = 3 if encoding == 'rgb8' else 2  # 16UC1: two bytes per pixel
    msg.step = 640 * channels
    msg.data = np.full(480 * 640 * channels, i % 251, np.uint8).tobytes()
    return msg


def joint_state(i: int) -> JointState:
    msg = JointState(name=['joint1', 'drive_joint'], position=[0.001 * i, 0.0])
    msg.header.stamp.sec = i
    return msg


def test_episode_records_every_message_and_metadata(graph, probe, tmp_path):
    out = tmp_path / 'episodes'
    pubs = {
        t: probe.create_publisher(c, t, RELIABLE)
        for t, c in [
            (RGB, Image),
            (DEPTH, Image),
            (INFO, CameraInfo),
            ('/joint_states', JointState),
            (EVENT, String),
            (EXTRA, String),
        ]
    }
    instruction = probe.create_publisher(String, '/gnfactor/instruction', LATCHED)
    instruction.publish(String(data='open the top drawer'))
    meta_pub = probe.create_publisher(String, '/recorder/metadata', LATCHED)
    meta_pub.publish(String(data=json.dumps({'task': 'open_drawer', 'variation': 2, 'seed': 7})))
    diag = Diagnostics(probe)
    graph(recorder(out, extra_topics=[EXTRA]))  # EXTRA's type comes from the graph
    wait_matched(*pubs.values())
    assert call(probe, '/recorder/stop').success is False  # nothing to stop yet
    started = call(probe, '/recorder/start')
    assert started.success, started.message
    assert call(probe, '/recorder/start').success is False  # one episode at a time

    sent: dict[str, list] = {t: [] for t in pubs}

    def send(topic, msg):
        pubs[topic].publish(msg)
        sent[topic].append(msg)

    info = CameraInfo(width=640, height=480, distortion_model='plumb_bob')
    info.k = [615.0, 0.0, 320.0, 0.0, 615.0, 240.0, 0.0, 0.0, 1.0]
    for i in range(12):
        send(RGB, image(i, 'rgb8'))
        send(DEPTH, image(i, '16UC1'))
        send(INFO, info)
        for j in range(3):
            send('/joint_states', joint_state(3 * i + j))
        if i % 4 == 0:
            send(EVENT, String(data=eb.keyframe_event(i // 4, note=f'mark {i}')))
        time.sleep(1 / 30)
    send(EXTRA, String(data='extra topic'))
    meta_pub.publish(String(data='{not json'))  # logged, ignored
    wait_for(
        lambda: '/recorder/metadata: data is not valid JSON' in read_log(tmp_path, 'record'),
        20.0,
        'bad metadata logged',
    )
    meta_pub.publish(String(data=json.dumps({'success': True, 'operator_note': 'clean run'})))
    wait_for(
        lambda: all(diag.received(t) == len(m) for t, m in sent.items()),
        20.0,
        'recorder diagnostics counting every message',
    )
    stopped = call(probe, '/recorder/stop')
    assert stopped.success, stopped.message
    summary = json.loads(stopped.message)
    bag = summary['path']
    assert bag == started.message and summary['complete']
    for topic, msgs in sent.items():
        assert summary['topics'][topic] == {
            'received': len(msgs),
            'written': len(msgs),
            'dropped': 0,
        }

    recorded: dict[str, list[bytes]] = {}
    times = []
    for m in eb.read_episode(bag):
        recorded.setdefault(m.topic, []).append(m.raw)
        times.append(m.t_ns)
    assert times == sorted(times)
    for topic, msgs in sent.items():
        # Same messages, same order. (Raw bytes are compared through rclpy's deserialiser:
        # CDR padding bytes are not deterministic, so re-serialising here differs from the wire.)
        assert [deserialize_message(r, type(msgs[0])) for r in recorded[topic]] == msgs, topic
    assert [eb.string_from_cdr(d) for d in recorded['/gnfactor/instruction']] == [
        'open the top drawer'
    ]  # latched before the episode, still in the bag
    assert [e['index'] for _, e in eb.keyframe_marks(bag)] == [0, 1, 2]

    meta = eb.read_episode_metadata(bag)
    assert meta['task'] == 'open_drawer' and meta['variation'] == 2 and meta['seed'] == 7
    assert meta['success'] is True and meta['operator_note'] == 'clean run'
    assert meta['instruction'] == 'open the top drawer'
    assert meta['robot_model'] == 'xarm6' and meta['complete'] is True
    assert meta['camera_calibration']['intrinsics']['k'] == list(info.k)
    assert meta['message_counts'][RGB]['written'] == 12
    assert meta['stop_time_ns'] > meta['start_time_ns']


def test_discarded_episode_leaves_nothing(graph, probe, tmp_path):
    out = tmp_path / 'episodes'
    pub = probe.create_publisher(JointState, '/joint_states', RELIABLE)
    diag = Diagnostics(probe)
    graph(recorder(out))
    wait_matched(pub)
    assert call(probe, '/recorder/discard').success is False  # nothing to discard
    started = call(probe, '/recorder/start')
    assert started.success and os.path.isdir(started.message)
    for i in range(50):
        pub.publish(joint_state(i))
        time.sleep(0.005)
    wait_for(lambda: diag.received('/joint_states') == 50, 20.0, 'messages received')
    time.sleep(0.4)  # a chunk is on disk by now: discarding must remove it too
    discarded = call(probe, '/recorder/discard')
    assert discarded.success and json.loads(discarded.message)['discarded']
    assert list(out.iterdir()) == []
    # The recorder goes on: the next episode is a normal one.
    assert call(probe, '/recorder/start').success
    pub.publish(joint_state(99))
    wait_for(lambda: diag.received('/joint_states') == 1, 20.0, 'message of episode 2')
    stopped = json.loads(call(probe, '/recorder/stop').message)
    assert [deserialize_message(m.raw, JointState) for m in eb.read_episode(stopped['path'])] == [
        joint_state(99)
    ]
    assert [p.name for p in out.iterdir()] == [os.path.basename(stopped['path'])]


def test_sigkill_leaves_a_readable_bag_that_is_never_overwritten(graph, probe, tmp_path):
    out = tmp_path / 'episodes'
    pub = probe.create_publisher(JointState, '/joint_states', RELIABLE)
    rgb = probe.create_publisher(Image, RGB, RELIABLE)
    diag = Diagnostics(probe)
    g = graph(recorder(out))
    wait_matched(pub, rgb)
    started = call(probe, '/recorder/start')
    assert started.success
    sent = []
    for i in range(150):
        msg = joint_state(i)
        pub.publish(msg)
        sent.append(msg)
        if i % 10 == 0:
            rgb.publish(image(i, 'rgb8'))
        time.sleep(0.01)
    wait_for(
        lambda: diag.received('/joint_states') == len(sent),
        20.0,
        f'all {len(sent)} messages received (diagnostics: {diag.values})',
    )
    time.sleep(0.6)  # > chunk_period: everything received is in a flushed chunk
    for i in range(150, 160):  # these may die with the recorder: still in its pending chunk
        pub.publish(joint_state(i))
    os.killpg(g.processes['record'].pid, signal.SIGKILL)
    g.processes['record'].wait(10)

    bag = started.message
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml'))
    with pytest.raises(eb.BagNotClosedError):
        next(eb.read_episode(bag))

    # The next recorder start recovers the bag (incomplete) and writes a new one beside it.
    # (DDS still lists the killed recorder's endpoints until their lease expires: wait for
    # the new process's own /diagnostics before talking to it.)
    diag.values = {}
    graph(recorder(out))
    wait_for(lambda: diag.values, 20.0, 'diagnostics of the new recorder')
    wait_for(lambda: os.path.exists(os.path.join(bag, 'metadata.yaml')), 20.0, 'bag recovered')
    recorded = [
        deserialize_message(m.raw, JointState) for m in eb.read_episode(bag, ['/joint_states'])
    ]
    assert recorded[: len(sent)] == sent  # nothing flushed before the kill was lost
    meta = eb.read_episode_metadata(bag)
    assert meta['recovered_message_counts'][RGB] == 15
    assert meta['recovered_message_counts']['/joint_states'] == len(recorded)
    assert meta['complete'] is False and 'did not close the bag' in meta['reason']
    wait_matched(pub)
    second = call(probe, '/recorder/start')
    assert second.success and second.message != bag
    stopped = call(probe, '/recorder/stop')
    assert stopped.success and json.loads(stopped.message)['complete']
    assert len(list(eb.read_episode(bag, ['/joint_states']))) == len(recorded)  # untouched
    assert sorted(p.name for p in out.iterdir()) == sorted(
        os.path.basename(p) for p in (bag, second.message)
    )
