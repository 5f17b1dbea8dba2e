"""`tasks` command: listing, --json, and errors for bad names/variations (no ROS graph)."""

import json

import pytest

from gnfactor_bringup.tasks_command import listing, main


def test_json_lists_every_task_with_all_instructions(capsys):
    assert main(['--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    from xarm_sim_bridge.tasks import TASKS

    # Every registered task, in the registry's order, with its count and base (the registry's
    # own values are tested in xarm_sim_bridge's test_tasks.py).
    assert [t['name'] for t in doc] == list(TASKS)
    assert {t['name']: t['variations'] for t in doc} == {
        n: task.variation_count() for n, task in TASKS.items()
    }
    assert {t['name']: t['base_task'] for t in doc} == {
        n: task.base_task or None for n, task in TASKS.items()
    }
    table5 = [t for t in doc if not t['base_task'] and not t['name'].startswith('kitchen_')]
    assert sum(t['variations'] for t in table5) == 166  # Table 5's total
    kitchen = {t['name']: t['variations'] for t in doc if t['name'].startswith('kitchen_')}
    assert kitchen == {'kitchen_oven': 4, 'kitchen_faucet': 4, 'kitchen_teapot': 4}
    assert {t['name']: t['keyframe_budget'] for t in doc} == {
        n: task.keyframe_budget for n, task in TASKS.items()
    }
    assert next(t for t in doc if t['name'] == 'open_n')['base_task'] == 'open_drawer'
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


def test_a_generalisation_task_is_never_collected(tmp_path, capsys):
    from gnfactor_bringup.collect_command import main as collect_main

    out = tmp_path / 'd'
    assert collect_main(['--task', 'open_n', '--episodes', '1', '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'open_n is a generalisation task of open_drawer' in err and 'collect open_drawer' in err
    assert not out.exists()
