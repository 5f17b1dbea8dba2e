"""Core tests of gnfactor_episodes.collection_index (no ROS): index.json of a collect run."""

import json

import pytest

from gnfactor_episodes.collection_index import (
    INDEX_FORMAT,
    CollectionIndex,
    CollectionIndexError,
    IndexEntry,
    read_collection_index,
    write_collection_index,
)

# index.json as `collect` wrote it before the format had its own package (abridged values).
WRITTEN = {
    'format': 'gnfactor-episodes/1',
    'task': 'slide_block',
    'variations': [1, 2],
    'requested': 2,
    'seed': 5,
    'nerf_views': 3,
    'camera_rate': 10.0,
    'max_replacements': 2,
    'approach_noise': 0.0,
    'replaced': 1,
    'episodes': [
        {
            'index': 2,
            'task': 'slide_block',
            'variation': 1,
            'seed': 7,
            'instruction': 'slide the block to blue target',
            'keyframes': 6,
            'statuses': ['SUCCEEDED'] * 6,
            'approach_shifts': [],
            'sim_seconds': 9.1,
            'wall_seconds': 4.2,
            'success': True,
            'path': 'episode_000002_slide_block_v1_s7',
            'nerf_views': 3,
            'messages': {'/camera/camera/color/image_raw': 91},
        }
    ],
    'failed': [
        {
            'index': 0,
            'task': 'slide_block',
            'variation': 1,
            'seed': 5,
            'instruction': 'slide the block to blue target',
            'keyframes': 2,
            'statuses': ['SUCCEEDED', 'ABORTED'],
            'approach_shifts': [[0.01, 0, 0]],
            'sim_seconds': 3.0,
            'wall_seconds': 1.5,
            'success': False,
            'reason': 'expert failed',
        }
    ],
    'complete': True,
    'errors': [],
}


def test_an_existing_index_reads_and_writes_back_the_same(tmp_path):
    (tmp_path / 'index.json').write_text(json.dumps(WRITTEN, indent=1))
    index = read_collection_index(tmp_path)
    assert index.task == 'slide_block' and index.replaced == 1 and index.complete
    kept, failed = index.episodes[0], index.failed[0]
    assert kept.path == 'episode_000002_slide_block_v1_s7' and kept.messages and kept.reason is None
    assert not failed.success and failed.reason == 'expert failed' and failed.path is None
    assert index.bag_paths(tmp_path) == [tmp_path / 'episode_000002_slide_block_v1_s7']
    (tmp_path / 'b').mkdir()
    out = write_collection_index(tmp_path / 'b', index)
    assert out == tmp_path / 'b' / 'index.json'
    doc = json.loads(out.read_text())
    assert doc == WRITTEN and list(doc) == list(WRITTEN)
    assert list(doc['episodes'][0]) == list(WRITTEN['episodes'][0])
    assert not list(tmp_path.glob('b/.*.tmp'))


def test_entries_are_added_by_index_and_unknown_keys_are_kept():
    index = CollectionIndex(task='t', variations=[0], requested=2)
    index.add(IndexEntry(index=1, task='t', path='b1', extra={'later': 1}))
    index.add(IndexEntry(index=0, task='t', path='b0'))
    index.add(IndexEntry(index=3, task='t', success=False, reason='no'))
    doc = index.to_dict()
    assert doc['format'] == INDEX_FORMAT
    assert [e['index'] for e in doc['episodes']] == [0, 1] and doc['episodes'][1]['later'] == 1
    assert 'path' not in doc['failed'][0] and 'reason' not in doc['episodes'][0]
    assert CollectionIndex.from_dict(doc) == index


def test_a_hand_made_list_of_bags_reads(tmp_path):
    index_path = tmp_path / 'mine.json'
    index_path.write_text(
        json.dumps(
            {
                'episodes': [
                    {'path': 'a', 'success': True},
                    {'path': 'b', 'success': False},
                    {'path': 'c'},
                ]
            }
        )
    )
    assert read_collection_index(index_path).bag_paths(tmp_path) == [tmp_path / 'a', tmp_path / 'c']


@pytest.mark.parametrize(
    'text, message',
    [
        ('{"episodes": ', 'not a readable collection index'),
        ('[1]', 'a JSON object expected'),
        ('{"format": "other/2", "episodes": []}', "format 'other/2'"),
        ('{"task": "t"}', 'no "episodes" list'),
        ('{"episodes": [{"index": 4}]}', 'kept episode 4 has no path'),
        ('{"episodes": ["a"]}', 'an entry must be a JSON object'),
        ('{"episodes": [], "failed": {}}', '"failed" is not a list'),
    ],
)
def test_what_is_not_an_index_is_refused_by_name(tmp_path, text, message):
    (tmp_path / 'index.json').write_text(text)
    with pytest.raises(CollectionIndexError, match=message) as info:
        read_collection_index(tmp_path)
    assert str(tmp_path / 'index.json') in str(info.value)
    with pytest.raises(CollectionIndexError, match='not a readable'):
        read_collection_index(tmp_path / 'missing.json')
