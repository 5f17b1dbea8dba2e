"""Core tests of gnfactor_episodes.events and .topics (no ROS)."""

import json

from gnfactor_episodes.events import keyframe_event, parse_keyframe_event
from gnfactor_episodes.topics import DEFAULT_TOPIC_TYPES, NERF_VIEW_TOPIC_TYPES, topic_type_entries


def test_keyframe_events_carry_exactly_the_fields_given():
    # What teleop_node and expert_agent sent before the format had its own package.
    assert json.loads(keyframe_event(2, source='teleop')) == {
        'event': 'keyframe',
        'index': 2,
        'source': 'teleop',
    }
    assert json.loads(
        keyframe_event(0, source='expert', note='', stamp=(12, 500), episode_id='e1')
    ) == {
        'event': 'keyframe',
        'index': 0,
        'source': 'expert',
        'note': '',
        'stamp': [12, 500],
        'episode_id': 'e1',
    }
    assert json.loads(keyframe_event(3)) == {'event': 'keyframe', 'index': 3}


def test_only_keyframe_marks_parse_as_marks():
    assert parse_keyframe_event(keyframe_event(1, note='grasp')) == {
        'event': 'keyframe',
        'index': 1,
        'note': 'grasp',
    }
    for text in ('not json', '[1]', '{"event": "start"}', '[' * 100_000):
        assert parse_keyframe_event(text) is None


def test_topic_types_are_the_recorder_parameter_form():
    entries = topic_type_entries({**DEFAULT_TOPIC_TYPES, **NERF_VIEW_TOPIC_TYPES})
    assert '/joint_states=sensor_msgs/msg/JointState' in entries
    assert '/sim/nerf_views/pose=geometry_msgs/msg/PoseStamped' in entries
    assert len(entries) == len(DEFAULT_TOPIC_TYPES) + 4
