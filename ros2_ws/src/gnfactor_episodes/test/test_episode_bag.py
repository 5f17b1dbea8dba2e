"""Core tests of gnfactor_episodes.episode_bag (no ROS): writing, metadata, recovery, full disk."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from datetime import datetime, timezone

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader

from gnfactor_episodes import episode_bag as eb

TS = eb.typestore()
IMAGE, STRING = 'sensor_msgs/msg/Image', 'std_msgs/msg/String'
TOPICS = {
    '/camera/camera/color/image_raw': (IMAGE, eb.qos_profile(False)),
    '/gnfactor/instruction': (STRING, eb.qos_profile(True)),
    '/gnfactor/episode/event': (STRING, eb.qos_profile(False)),
}


def image_cdr(i: int, side: int = 640) -> bytes:
    T = TS.types
    msg = T[IMAGE](
        T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](i, 0), 'cam'),
        side * 3 // 4,
        side,
        'rgb8',
        0,
        side * 3,
        np.full(side * 3 // 4 * side * 3, i % 251, np.uint8),
    )
    return TS.serialize_cdr(msg, IMAGE)


def string_cdr(text: str) -> bytes:
    return TS.serialize_cdr(TS.types[STRING](text), STRING)


def write_episode(path, n=8, side=640, metadata=None, **kw):
    """Write an episode of n images, one instruction and a keyframe event every 4 frames."""
    w = eb.EpisodeWriter(path, metadata=metadata or {}, min_free_bytes=0, reserve_bytes=4096, **kw)
    w.start(TOPICS, start_ns=1_000)
    sent = [('/gnfactor/instruction', 1_000, string_cdr('open the drawer'))]
    for i in range(n):
        sent.append(('/camera/camera/color/image_raw', 2_000 + i * 10, image_cdr(i, side)))
        if i % 4 == 0:
            sent.append(
                (
                    '/gnfactor/episode/event',
                    2_001 + i * 10,
                    string_cdr(eb.keyframe_event(i // 4, note=f'k{i}')),
                )
            )
    for topic, t, data in sent:
        assert w.put(topic, t, data)
    return w, sent


def test_bag_has_every_message_and_metadata_round_trips(tmp_path):
    path = eb.new_episode_path(tmp_path)
    calib = {'intrinsics': {'k': [615.0, 0, 320, 0, 615, 240, 0, 0, 1]}, 'extrinsics': None}
    w, sent = write_episode(
        path,
        metadata={
            'task': 'open_drawer',
            'variation': 3,
            'seed': 11,
            'camera_calibration': calib,
            'robot_model': 'xarm6',
        },
    )
    w.update_metadata({'success': False, 'operator_note': 'slipped', 'instruction': 'open it'})
    result = w.stop()
    assert result.complete and result.reason == ''
    assert sorted(os.listdir(path)) == [f'{path.name}.mcap', 'metadata.yaml']  # no leftovers
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == len(sent)
    latched = [
        t
        for t in info['topics_with_message_count']
        if t['topic_metadata']['name'] == '/gnfactor/instruction'
    ][0]
    assert latched['topic_metadata']['offered_qos_profiles'][0]['durability'] == 'transient_local'

    got = [(m.topic, m.t_ns, m.raw) for m in eb.read_episode(path)]
    assert got == sorted(sent, key=lambda s: s[1])  # byte-identical, receive-time order
    assert [e['index'] for _, e in eb.keyframe_marks(path)] == [0, 1]

    meta = eb.read_episode_metadata(path)
    assert (meta['task'], meta['variation'], meta['seed']) == ('open_drawer', 3, 11)
    assert meta['success'] is False and meta['operator_note'] == 'slipped'
    assert meta['camera_calibration'] == calib and meta['complete'] is True
    assert meta['message_counts']['/camera/camera/color/image_raw'] == {
        'received': 8,
        'written': 8,
        'dropped': 0,
    }
    assert meta['start_time_ns'] == 1_000 and 'reason' not in meta
    # Started on the caller's clock (sim time) and stopped without a time: the last message's.
    assert meta['stop_time_ns'] == max(t for _, t, _ in sent)


def test_stop_time_is_on_the_callers_clock(tmp_path):
    w, sent = write_episode(tmp_path / 'ep')
    w.stop(stop_ns=123_456_789)
    meta = eb.read_episode_metadata(tmp_path / 'ep')
    assert meta['start_time_ns'] == 1_000 and meta['stop_time_ns'] == 123_456_789


def test_messages_received_before_the_start_are_left_out(tmp_path):
    w = eb.EpisodeWriter(tmp_path / 'ep', min_free_bytes=0, reserve_bytes=4096)
    w.start(TOPICS, start_ns=5_000)
    assert w.put('/camera/camera/color/image_raw', 4_999, image_cdr(1, 64))  # before the start
    assert w.put('/camera/camera/color/image_raw', 5_000, image_cdr(2, 64))
    assert w.stop().complete
    assert [m.t_ns for m in eb.read_episode(tmp_path / 'ep')] == [5_000]
    counts = eb.read_episode_metadata(tmp_path / 'ep')['message_counts']
    assert counts['/camera/camera/color/image_raw'] == {'received': 1, 'written': 1, 'dropped': 0}


def test_zstd_compression_is_readable_and_smaller(tmp_path):
    plain, _ = write_episode(tmp_path / 'plain')
    plain.stop()
    packed, sent = write_episode(tmp_path / 'zstd', compression='zstd')
    packed.stop()
    size = {k: next((tmp_path / k).glob('*.mcap')).stat().st_size for k in ('plain', 'zstd')}
    assert size['zstd'] < size['plain'] / 10  # constant images compress very well
    assert [m.raw for m in eb.read_episode(tmp_path / 'zstd')] == [
        d for _, _, d in sorted(sent, key=lambda s: s[1])
    ]
    with pytest.raises(ValueError, match='compression'):
        eb.EpisodeWriter(tmp_path / 'x', compression='lz5')


def test_recover_keeps_every_complete_chunk(tmp_path):
    """A bag cut anywhere (as a SIGKILL leaves it) recovers to a prefix of what was written."""
    path = tmp_path / 'episode'
    w, sent = write_episode(path, n=12, metadata={'task': 'stack_blocks'})
    w.stop()
    expected = [d for _, _, d in sorted(sent, key=lambda s: s[1])]
    mcap = next(path.glob('*.mcap'))
    size = mcap.stat().st_size
    seen = set()
    for cut in (size - 3000, size // 2, size // 3 + 17, 1_200_000, 100):
        bag = tmp_path / f'episode_cut{cut}'
        shutil.copytree(path, bag)
        (bag / 'metadata.yaml').unlink()
        (bag / eb.SIDECAR).write_text(json.dumps({'task': 'stack_blocks', 'seed': 5}))
        with open(bag / mcap.name, 'r+b') as f:
            f.truncate(cut)
        with pytest.raises(eb.BagNotClosedError):
            eb.read_episode_metadata(bag)
        assert eb.unclosed_bags(tmp_path) == [bag]
        meta = eb.recover_bag(bag)
        got = [m.raw for m in eb.read_episode(bag)]
        assert got == expected[: len(got)]  # a prefix, nothing reordered or corrupted
        assert len(got) == len(expected) if cut == size - 3000 else len(got) < len(expected)
        seen.add(len(got))
        with Reader(bag) as reader:  # the rewritten MCAP summary agrees with the data
            assert sum(c.msgcount for c in reader.connections) == len(got)
        assert meta['task'] == 'stack_blocks' and meta['seed'] == 5
        assert eb.read_episode_metadata(bag)['complete'] is False
        assert not (bag / eb.SIDECAR).exists()
    assert len(seen) >= 4 and max(seen) == len(expected)  # a cut summary loses no data
    # Re-closing a closed bag changes nothing it holds.
    before = eb.read_episode_metadata(path)
    eb.recover_bag(path, metadata={'complete': True})
    assert [m.raw for m in eb.read_episode(path)] == expected
    assert eb.read_episode_metadata(path)['task'] == before['task']


def test_new_episode_path_never_reuses_a_name(tmp_path):
    now = datetime(2026, 5, 1, 12, 0, 0, tzinfo=timezone.utc)
    first = eb.new_episode_path(tmp_path, now)
    assert first.name == 'episode_20260501T120000_0'
    first.mkdir()  # e.g. an unclosed bag left by a killed recorder
    second = eb.new_episode_path(tmp_path, now)
    assert second.name == 'episode_20260501T120000_1'
    w = eb.EpisodeWriter(first, min_free_bytes=0, reserve_bytes=0)
    with pytest.raises(eb.EpisodeError, match='exists'):
        w.start(TOPICS)


def test_discard_leaves_nothing(tmp_path):
    w, _ = write_episode(tmp_path / 'ep', n=4, chunk_period=0.0)
    time.sleep(0.3)  # chunks are on disk
    result = w.discard()
    assert result.discarded and not result.complete
    assert list(tmp_path.iterdir()) == []
    assert not w.put('/gnfactor/episode/event', 5, b'x')  # not recording any more


def test_low_disk_space_stops_episode_incomplete(tmp_path, monkeypatch):
    w, sent = write_episode(tmp_path / 'ep', n=4)
    time.sleep(0.2)
    monkeypatch.setattr(eb, 'free_bytes', lambda path: 1000)
    w.min_free_bytes = 1 << 20
    deadline = time.monotonic() + 5
    while w.active and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not w.active
    result = w.stop()
    assert not result.complete and 'disk nearly full' in result.reason
    meta = eb.read_episode_metadata(tmp_path / 'ep')
    assert meta['complete'] is False and 'disk nearly full' in meta['reason']
    list(eb.read_episode(tmp_path / 'ep'))  # closed and readable
    with pytest.raises(eb.EpisodeError, match='MiB free'):  # and no new episode starts
        eb.EpisodeWriter(tmp_path / 'ep2', min_free_bytes=1 << 20).start(TOPICS)


FULL_DISK_SCRIPT = r"""
import resource, signal, sys, time
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG instead
from gnfactor_episodes import episode_bag as eb
import test_episode_bag as t
resource.setrlimit(resource.RLIMIT_FSIZE, (3_000_000, resource.RLIM_INFINITY))
w, sent = t.write_episode(sys.argv[1], n=12)
r = w.stop()
print(r.complete, r.reason)
"""


def test_write_error_stops_episode_cleanly(tmp_path):
    """A real failing write: the file size limit (RLIMIT_FSIZE) makes write() fail like ENOSPC."""
    bag = tmp_path / 'ep'
    env = {
        **os.environ,
        'PYTHONPATH': os.pathsep.join(
            [os.path.dirname(__file__), os.environ.get('PYTHONPATH', '')]
        ),
    }
    out = subprocess.run(
        [sys.executable, '-c', FULL_DISK_SCRIPT, str(bag)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith('False disk write failed (EFBIG')
    meta = eb.read_episode_metadata(bag)
    assert meta['complete'] is False and 'EFBIG' in meta['reason']
    got = list(eb.read_episode(bag))
    assert 1 <= len([m for m in got if m.topic.endswith('image_raw')]) < 12
    assert not (bag / eb.RESERVE).exists() and not (bag / eb.SIDECAR).exists()


def test_queue_limit_drops_are_counted_and_mark_incomplete(tmp_path):
    w = eb.EpisodeWriter(
        tmp_path / 'ep', min_free_bytes=0, reserve_bytes=0, max_queue_bytes=2_000_000
    )
    w.start(TOPICS, start_ns=0)
    accepted = [w.put('/camera/camera/color/image_raw', i, image_cdr(i)) for i in range(40)]
    result = w.stop()
    dropped = result.counts['/camera/camera/color/image_raw']['dropped']
    assert dropped == accepted.count(False) and dropped > 0
    assert not result.complete and 'dropped' in result.reason


def test_json_helpers_reject_bad_input():
    with pytest.raises(ValueError, match='/recorder/metadata: data is not valid JSON'):
        eb.parse_json_object('{"task": ', '/recorder/metadata')
    with pytest.raises(ValueError, match='must be a JSON object'):
        eb.parse_json_object('[1, 2]', '/gnfactor/episode/event')
    assert eb.decode_custom_data({'a': '{"b": 1}', 'raw': 'not json'}) == {
        'a': {'b': 1},
        'raw': 'not json',
    }
    assert json.loads(eb.keyframe_event(3, note='grasp')) == {
        'event': 'keyframe',
        'index': 3,
        'note': 'grasp',
    }
    assert eb.is_known_type(IMAGE) and not eb.is_known_type('xarm_msgs/msg/RobotMsg')


def test_metadata_is_checked_before_it_reaches_an_episode():
    assert eb.parse_metadata(
        '{"task": "open_drawer", "variation": 2, "seed": 7, "success": true, '
        '"camera_calibration": {"k": [1.5]}, "extra": [1, "a"]}'
    ) == {
        'task': 'open_drawer',
        'variation': 2,
        'seed': 7,
        'success': True,
        'camera_calibration': {'k': [1.5]},
        'extra': [1, 'a'],
    }
    bad = {
        '{"seed": NaN}': 'NaN is not a number JSON allows',
        '{"extra": {"x": 1e999}}': r'extra.x is inf \(values must be finite\)',
        '{"variation": -1}': 'variation must be >= 0',
        '{"variation": true}': 'variation must be int, got bool',
        '{"success": "yes"}': 'success must be bool, got str',
        '{"task": 3}': 'task must be str',
        '{"complete": true}': r"keys \['complete'\] are written by the recorder itself",
        '{"start_time_ns": 5}': 'written by the recorder itself',
        json.dumps({'operator_note': 'x' * 5000}): 'string of 5000 characters',
        json.dumps({f'k{i}': i for i in range(300)}): '300 keys, more than 256',
        json.dumps({'a': 'x' * 70000}): 'bytes, more than 65536',
        '[' * 20000 + ']' * 20000: 'nested too deeply|must be a JSON object',
        '{"a": ' + '[' * 30 + ']' * 30 + '}': 'nested more than 16 levels',
    }
    for text, reason in bad.items():
        with pytest.raises(ValueError, match=reason):
            eb.parse_metadata(text)


def test_output_dir_that_cannot_hold_bags_is_an_episode_error(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    with pytest.raises(
        eb.EpisodeError, match=f'output_dir {blocker} exists but is not a directory'
    ):
        eb.check_output_dir(blocker)
    with pytest.raises(eb.EpisodeError, match=f'cannot be created: {blocker} is a file'):
        eb.check_output_dir(blocker / 'sub' / 'episodes')
    w = eb.EpisodeWriter(blocker / 'sub' / 'episode_x', min_free_bytes=0, reserve_bytes=4096)
    with pytest.raises(eb.EpisodeError, match='is a file, not a directory'):
        w.start(TOPICS)
    assert eb.check_output_dir(tmp_path / 'new' / 'dir').is_dir()  # created, parents too


def test_camera_intrinsics_with_nan_are_refused():
    T = TS.types
    info = T['sensor_msgs/msg/CameraInfo'](
        T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](0, 0), 'cam'),
        480,
        640,
        'plumb_bob',
        np.zeros(5),
        np.array([600.0, 0, 320, 0, float('nan'), 240, 0, 0, 1]),
        np.eye(3).reshape(-1),
        np.zeros(12),
        0,
        0,
        T['sensor_msgs/msg/RegionOfInterest'](0, 0, 0, 0, False),
    )
    with pytest.raises(ValueError, match='CameraInfo.k holds a NaN'):
        eb.camera_intrinsics_from_cdr(TS.serialize_cdr(info, 'sensor_msgs/msg/CameraInfo'))


def test_a_flood_of_metadata_updates_does_not_pile_up(tmp_path, monkeypatch):
    writes = []
    real_write = eb._write_json_atomic

    def slow_write(path, value):  # episode.json on a slow disk: 2 ms a write
        writes.append(path)
        time.sleep(0.002)
        real_write(path, value)

    monkeypatch.setattr(eb, '_write_json_atomic', slow_write)
    w, _ = write_episode(tmp_path / 'ep', n=2)
    for i in range(3000):
        w.update_metadata({'operator_note': f'note {i}', 'blob': 'x' * 2000})
    result = w.stop()
    assert result.complete
    meta = eb.read_episode_metadata(tmp_path / 'ep')
    assert meta['operator_note'] == 'note 2999'  # the last update wins, none lost
    # One episode.json write per update would be 3000 (6 s of disk time, the queue growing
    # meanwhile): updates that queue up are written together.
    assert len(writes) < 300, len(writes)
