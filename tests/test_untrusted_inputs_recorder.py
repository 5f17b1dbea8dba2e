"""Untrusted input to `record` (gnfactor_episodes).

A bad output_dir, bad metadata, bad recorded payloads.

One recorder process serves the whole module; after every bad input it must still be alive,
answer its services and record a correct episode. Refusals are checked in its log.
Run: . scripts/env.sh && python -m pytest -q tests/test_untrusted_inputs_recorder.py
"""

from __future__ import annotations

import json
import os
from types import SimpleNamespace

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_episodes import episode_bag as eb

from support import wait_for
from untrusted_support import ModuleGraph, ModuleProbe

os.environ.setdefault(
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    str(share_path('gnfactor_bringup', 'config', 'fastdds_large_data.xml')),
)
INFO = '/camera/camera/color/camera_info'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class Diagnostics:
    """The recorder's last /diagnostics values."""

    def __init__(self, node) -> None:
        self.values: dict[str, str] = {}
        self.level = None
        node.create_subscription(DiagnosticArray, '/diagnostics', self._cb, 10)

    def _cb(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'recorder: episode':
                self.values = {kv.key: kv.value for kv in status.values}
                self.level = status.level

    def received(self, topic: str) -> int:
        value = self.values.get(topic, '')
        return int(value.split()[1]) if value.startswith('received') else -1


@pytest.fixture(scope='module')
def rec(tmp_path_factory):
    """Run one recorder whose output_dir lies under a regular file; give it, the probe, diagnostics.

    A regular file because, as root, chmod cannot make a directory unwritable. The fixture gives
    the recorder, the probe, and the recorder's diagnostics.
    """
    base = tmp_path_factory.mktemp('untrusted_recorder')
    blocker = base / 'blocker'
    blocker.write_text('a regular file where a directory should be')
    graph = ModuleGraph(base)
    probe = ModuleProbe('untrusted_recorder_probe')
    diag = Diagnostics(probe.node)
    graph.start(
        NodeProcess(
            'gnfactor_episodes',
            'record',
            params_files=[share_path('gnfactor_episodes', 'config', 'record.yaml')],
            parameters={
                'output_dir': str(blocker / 'episodes'),
                'chunk_period': 0.2,
                'min_free_bytes': 1 << 20,
                'discovery_period': 0.2,
            },
        )
    )
    clients = {
        name: probe.node.create_client(Trigger, f'/recorder/{name}')
        for name in ('start', 'stop', 'discard')
    }
    yield SimpleNamespace(
        graph=graph, node=probe.node, diag=diag, base=base, blocker=blocker, clients=clients
    )
    graph.stop()
    probe.close()


def call(rec, name: str) -> Trigger.Response:
    client = rec.clients[name]
    wait_for(client.service_is_ready, 30.0, f'service /recorder/{name}')
    future = client.call_async(Trigger.Request())
    wait_for(future.done, 20.0, f'/recorder/{name} response')
    assert rec.graph.alive('record'), f'the recorder died:\n{rec.graph.log("record")[-3000:]}'
    return future.result()


def set_output_dir(rec, value: str):
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(rec.node, 'record')
    wait_for(lambda: client.services_are_ready(), 30.0, 'the recorder parameter services')
    future = client.set_parameters([Parameter('output_dir', value=value)])
    wait_for(future.done, 20.0, 'set_parameters response')
    return future.result().results[0]


def test_unwritable_output_dir_refuses_each_start_until_fixed(rec):
    blocked = rec.blocker / 'episodes'
    reason = f'output_dir {blocked} cannot be created: {rec.blocker} is a file, not a directory'
    rec.graph.wait_log('record', f'parameter output_dir: {reason}; /recorder/start refuses')
    for _ in range(2):  # refused each time, and the node keeps answering
        started = call(rec, 'start')
        assert started.success is False and started.message == reason, started.message
    assert call(rec, 'stop').message == 'not recording'
    wait_for(
        lambda: rec.diag.values.get('output_dir_error') == reason,
        10.0,
        f'the output_dir error in the diagnostics ({rec.diag.values})',
    )
    assert rec.diag.level == DiagnosticStatus.ERROR  # while it cannot record
    # The user fixes the path: no restart, the next start works.
    rec.blocker.unlink()
    rec.blocker.mkdir()
    started = call(rec, 'start')
    assert started.success, started.message
    assert started.message.startswith(str(blocked) + '/episode_')
    stopped = call(rec, 'stop')
    assert stopped.success and json.loads(stopped.message)['complete'], stopped.message
    assert eb.read_episode_metadata(started.message)['complete'] is True
    wait_for(lambda: rec.diag.values.get('output_dir_error') == 'none', 10.0, 'the error cleared')


def test_output_dir_changed_at_run_time_is_checked_at_each_start(rec):
    plain = rec.base / 'plain_file'
    plain.write_text('x')
    assert set_output_dir(rec, str(plain)).successful  # accepted, applies to the next episode
    rec.graph.wait_log(
        'record', f'parameter output_dir: output_dir {plain} exists but is not a directory'
    )
    started = call(rec, 'start')
    assert (
        not started.success
        and started.message == f'output_dir {plain} exists but is not a directory'
    )
    empty = set_output_dir(rec, '  ')
    assert not empty.successful and 'non-empty' in empty.reason
    good = rec.base / 'good'
    assert set_output_dir(rec, str(good)).successful
    started = call(rec, 'start')
    assert started.success and started.message.startswith(str(good) + '/episode_'), started.message
    assert call(rec, 'stop').success


def test_bad_metadata_and_payloads_are_refused_and_the_episode_stays_correct(rec):
    assert set_output_dir(rec, str(rec.base / 'metadata')).successful
    meta = rec.node.create_publisher(String, '/recorder/metadata', LATCHED)
    meta.publish(String(data=json.dumps({'task': 'push_buttons', 'seed': 3})))
    wait_for(
        lambda: rec.diag.values.get('metadata_keys') == '2',
        20.0,
        f'the setup in the diagnostics ({rec.diag.values})',
    )
    bad = [
        ('{"task": ', 'data is not valid JSON'),
        ('{"seed": NaN}', 'NaN is not a number JSON allows'),
        ('{"complete": true, "task": "x"}', "keys ['complete'] are written by the recorder itself"),
        ('{"success": "yes"}', "success must be bool, got str 'yes'"),
        (json.dumps({'operator_note': 'x' * 70000}), 'data is 70021 bytes, more than 65536'),
    ]
    for text, reason in bad:
        meta.publish(String(data=text))
        rec.graph.wait_log('record', reason)
    assert '; ignored' in rec.graph.log('record')

    info = rec.node.create_publisher(CameraInfo, INFO, RELIABLE)
    instruction = rec.node.create_publisher(String, '/gnfactor/instruction', LATCHED)
    wait_for(
        lambda: info.get_subscription_count() > 0 and instruction.get_subscription_count() > 0,
        30.0,
        'the recorder subscribed to camera_info and the instruction',
    )
    started = call(rec, 'start')
    assert started.success, started.message
    meta.publish(String(data=json.dumps({f'k{i}': i for i in range(200)})))
    wait_for(
        lambda: int(rec.diag.values.get('metadata_keys', 0)) >= 200,
        20.0,
        f'200 more metadata keys ({rec.diag.values.get("metadata_keys")})',
    )
    meta.publish(String(data=json.dumps({f'extra{i}': i for i in range(100)})))
    rec.graph.wait_log('record', 'metadata keys, more than 256; ignored')
    nan_info = CameraInfo(width=640, height=480, distortion_model='plumb_bob')
    nan_info.k = [615.0, 0.0, 320.0, 0.0, float('nan'), 240.0, 0.0, 0.0, 1.0]
    info.publish(nan_info)
    instruction.publish(String(data='push ' * 1000))
    wait_for(
        lambda: rec.diag.received(INFO) == 1 and rec.diag.received('/gnfactor/instruction') >= 1,
        20.0,
        f'the camera info and instruction recorded ({rec.diag.values})',
    )
    stopped = call(rec, 'stop')
    assert stopped.success, stopped.message
    summary = json.loads(stopped.message)
    assert summary['complete'] and summary['topics'][INFO]['written'] == 1  # the bag keeps it
    rec.graph.wait_log('record', 'cannot read intrinsics: CameraInfo.k holds a NaN')
    rec.graph.wait_log('record', 'the instruction has 5000 characters, more than 4096: left out')
    got = eb.read_episode_metadata(started.message)
    assert got['task'] == 'push_buttons' and got['seed'] == 3 and got['complete'] is True
    assert got['k199'] == 199 and 'extra0' not in got and 'success' not in got
    assert 'instruction' not in got and 'intrinsics' not in got.get('camera_calibration', {})
    assert rec.diag.values.get('callback_errors') == '0'
    assert int(rec.diag.values['metadata_refused']) == len(bad) + 1
    assert call(rec, 'start').success and call(rec, 'discard').success  # still works
