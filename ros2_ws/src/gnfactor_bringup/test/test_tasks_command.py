"""`tasks` command: listing, --json, and errors for bad names/variations (no ROS graph)."""

import json

import pytest

from gnfactor_bringup.tasks_command import listing, main


def test_json_lists_every_task_with_all_instructions(capsys):
    assert main(['--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    counts = {t['name']: t['variations'] for t in doc}
    assert counts == {
        'open_drawer': 3,
        'turn_tap': 2,
        'slide_block': 4,
        'push_buttons': 50,
        'stack_blocks': 60,
    }
    for t in doc:
        assert len(t['instructions']) == t['variations']
    stack = next(t for t in doc if t['name'] == 'stack_blocks')
    assert stack['instructions']['0'] == 'stack 2 red blocks'


def test_text_listing_of_one_variation(capsys):
    assert main(['turn_tap', '1']) == 0
    out = capsys.readouterr().out
    assert 'turn_tap: 2 variations' in out and 'turn right tap' in out
    assert 'turn left tap' not in out


@pytest.mark.parametrize(
    'argv, message',
    [
        (['fly'], "unknown task 'fly'"),
        (['open_drawer', '3'], 'variation 3 is not in 0..2'),
        (['push_buttons', '-1'], 'variation -1'),
    ],
)
def test_bad_task_or_variation_is_an_error(capsys, argv, message):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.out == ''


def test_listing_filters():
    assert [t['name'] for t in listing('slide_block')] == ['slide_block']
    assert listing('open_drawer', 2)[0]['instructions'] == {'2': 'open the top drawer'}
