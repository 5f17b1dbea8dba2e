"""evaluate's per-episode trace of act's events and its success summary (no ROS graph)."""

import time

import pytest

from gnfactor_bringup.evaluate_command import (
    active_episode,
    episode_trace,
    evaluation_plan,
    failures,
    last_keyframe_stamp,
    markdown,
    own_episode,
    summarise,
    table8,
)


def _keyframe(i, x):
    return {
        'event': 'keyframe',
        'episode': 3,
        'index': i,
        'stamp': [1, 0],
        'position': [x, 0.0, 0.2],
        'quaternion': [0.0, 0.0, 0.0, 1.0],
        'gripper_open': i != 1,
        'ignore_collisions': True,
        'latency_ms': 80.0,
        'inference_ms': 60.0,
    }


def test_trace_pairs_each_keyframe_with_its_outcome():
    events = [
        {'event': 'started', 'episode': 3},
        _keyframe(0, 0.4),
        _keyframe(1, 0.5),
        _keyframe(2, 0.45),
        {
            'event': 'finished',
            'episode': 3,
            'reason': 'instruction cleared',
            'keyframes': 2,
            'outcomes': ['SUCCEEDED', 'ABORTED'],
        },
    ]
    trace = episode_trace(events)
    assert trace['outcomes'] == ['SUCCEEDED', 'ABORTED']
    assert [k['position'][0] for k in trace['keyframes']] == [0.4, 0.5, 0.45]
    assert [k.get('outcome') for k in trace['keyframes']] == ['SUCCEEDED', 'ABORTED', None]
    assert trace['keyframes'][1]['gripper_open'] is False
    assert 'stamp' not in trace['keyframes'][0] and 'episode' not in trace['keyframes'][0]


def test_trace_of_an_episode_without_events_is_empty():
    assert episode_trace([]) == {'keyframes': [], 'outcomes': []}


def test_summary_is_mean_and_population_std_over_seeds():
    jobs = evaluation_plan({'open_drawer': [0, 1]}, episodes=2, seeds=2, seed=100)
    assert [(j.variation, j.seed, j.group) for j in jobs[:4]] == [
        (0, 100, 0),
        (0, 101, 0),
        (1, 100, 0),
        (1, 101, 0),
    ]
    assert jobs[4].seed == 1100 and jobs[4].group == 1
    wins = {0: [True, True, True, False], 1: [False, False, False, False]}  # per job order
    rows = [
        {
            'task': j.task,
            'variation': j.variation,
            'group': j.group,
            'success': wins[j.variation][(j.group * 2) + j.seed % 2],
        }
        for j in jobs
    ]
    s = summarise(rows, seeds=2)['open_drawer']
    assert s['variations']['0']['per_seed'] == [100.0, 50.0]
    assert s['variations']['0']['mean'] == 75.0 and s['variations']['0']['std'] == 25.0
    assert s['all']['per_seed'] == [50.0, 25.0] and s['all']['episodes'] == 8
    # Table 8's form: successes out of N per seed, all variations of a task together.
    rows += [{'task': 'open_n', 'variation': 0, 'group': g, 'success': g == 1} for g in (0, 1)]
    assert table8(rows, seeds=2).splitlines() == [
        '| task | seed 0 | seed 1 | success % |',
        '|---|---|---|---|',
        '| open_drawer | 2/4 | 1/4 | 37.5 +- 12.5 |',
        '| open_n | 0/1 | 1/1 | 50.0 +- 50.0 |',
    ]


def test_failures_lists_each_failed_episode_with_how_the_task_was_left():
    rows = [
        {'index': 2, 'task': 'push_buttons', 'variation': 1, 'seed': 100002, 'success': False,
         'instruction': 'push the lime button', 'end': 'budget',
         'final_state': {'pressed': ['orange']}},
        {'index': 0, 'task': 'push_buttons', 'variation': 1, 'seed': 100000, 'success': True,
         'instruction': 'push the lime button', 'end': 'success',
         'final_state': {'pressed': ['lime']}},
        {'index': 1, 'task': 'open_drawer', 'variation': 0, 'seed': 100001, 'success': False,
         'instruction': 'open the bottom drawer', 'statuses': ['SUCCEEDED', 'ABORTED'],
         'final_state': {'openings': [0.0] * 40}},
        {'index': 3, 'task': 'turn_tap', 'variation': 0, 'seed': 100003, 'success': False,
         'instruction': 'turn left tap', 'end': 'timeout'},  # written before final_state
    ]  # fmt: skip
    lines = failures(rows, width=60).splitlines()
    assert lines[2:] == [
        '| open_drawer | 0 | 100001 | open the bottom drawer | SUCCEEDED, ABORTED | '
        + '{"openings": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0...'
        + ' |',
        '| push_buttons | 1 | 100002 | push the lime button | budget | {"pressed": ["orange"]} |',
        '| turn_tap | 0 | 100003 | turn left tap | timeout | - |',
    ]
    assert len(lines[2].split(' | ')[-1]) == 60 + 2  # the cut state and the closing ' |'
    assert failures([rows[1]]) == ''


def test_an_episode_is_matched_to_its_own_act_episode():
    # act's previous episode was still running when the new instruction came: its
    # 'new instruction' end must not be taken for the new episode's end.
    events = [
        {'event': 'finished', 'episode': 4, 'reason': 'new instruction'},
        {'event': 'started', 'episode': 5, 'instruction': 'push the lime button'},
        {'event': 'keyframe', 'episode': 5, 'index': 0},
        {'event': 'finished', 'episode': 5, 'reason': 'budget', 'outcomes': ['SUCCEEDED']},
    ]
    assert own_episode(events[:1], 'push the lime button') == []
    assert [e['event'] for e in own_episode(events, 'push the lime button')] == [
        'started',
        'keyframe',
        'finished',
    ]
    assert own_episode(events, 'push the gray button') == []
    assert own_episode(events, 'push the lime button')[-1]['reason'] == 'budget'


def test_the_running_act_episode_is_the_last_started_one_not_finished():
    assert active_episode([]) is None
    started = [{'event': 'started', 'episode': 1}]
    assert active_episode(started) == 1
    assert active_episode(started + [{'event': 'finished', 'episode': 1}]) is None
    assert (
        active_episode(
            started
            + [
                {'event': 'finished', 'episode': 1},
                {'event': 'started', 'episode': 2},
                {'event': 'keyframe', 'episode': 2},
            ]
        )
        == 2
    )


def test_keyframe_lines_give_inference_and_wall_latency():
    from gnfactor_bringup.evaluate_command import describe_policy_event

    line = describe_policy_event(
        {
            **_keyframe(1, 0.4),
            'latency_wall_ms': 95.4,
            'observation_wait_wall_ms': 210.0,
            'latency_ms': 1430.0,
        }
    )
    assert 'inference 60 ms' in line and 'published 95 ms (wall) after its cloud arrived' in line
    assert '210 ms (wall) after the previous keyframe ended' in line
    assert "1430 ms on the ROS clock from the cloud's stamp" in line
    assert 'wall' not in describe_policy_event(_keyframe(0, 0.4))  # an older act: no wall fields


def test_gif_frames_last_as_long_as_the_stamps_say():
    from gnfactor_bringup.evaluate_command import gif_durations_ms

    # frames lost under load: 0.1 s, then 0.5 s gaps; a backward stamp gets one period
    assert gif_durations_ms([1.0, 1.1, 1.6, 1.5], 10.0) == [100, 500, 100, 100]
    assert gif_durations_ms([2.0], 10.0) == [100]


def test_each_task_gets_its_own_keyframe_budget(tmp_path):
    from gnfactor_bringup.evaluate_command import _parse, budget_record, validate

    def budgets(*argv):
        args = _parse(['--episodes', '1', '--out', str(tmp_path / 'o'), *argv])
        validate(args)
        return args.keyframe_budgets

    assert budgets('--task', 'push_buttons') == {'push_buttons': 8}  # act's KEYFRAME_BUDGET
    # Not the largest for all (20 keyframes for push_buttons would score another task).
    assert budgets('--task', 'push_buttons', 'stack_blocks') == {
        'push_buttons': 8,
        'stack_blocks': 20,
    }
    assert budgets('--task', 'put_in_drawer') == {'put_in_drawer': 16}
    assert budgets('--task', 'stack_blocks', 'push_buttons', '--keyframe-budget', '5') == {
        'stack_blocks': 5,
        'push_buttons': 5,
    }
    # results.json and the card: one number when every task has it, else each task's.
    assert budget_record({'a': 8, 'b': 8}) == 8
    assert budget_record({'a': 8, 'b': 20}) == {'a': 8, 'b': 20}
    assert budget_record({}) is None


def test_per_task_plan_takes_the_variations_in_turn():
    # RLBench's protocol: N episodes per task and seed, episode i on the (i mod V)-th variation.
    jobs = evaluation_plan({'push_buttons': [1, 3, 4]}, episodes=5, seeds=2, seed=200000,
                           per_task=True)  # fmt: skip
    assert len(jobs) == 10 and [j.index for j in jobs] == list(range(10))
    assert [(j.variation, j.seed, j.group) for j in jobs[:5]] == [
        (1, 200000, 0), (3, 200001, 0), (4, 200002, 0), (1, 200003, 0), (3, 200004, 0),
    ]  # fmt: skip
    assert [j.seed for j in jobs[5:]] == [201000, 201001, 201002, 201003, 201004]
    rows = [{'task': j.task, 'variation': j.variation, 'group': j.group, 'success': j.seed % 2 == 0}
            for j in jobs]  # fmt: skip
    s = summarise(rows, seeds=2)['push_buttons']
    assert s['all']['episodes'] == 10 and s['all']['per_seed'] == [60.0, 60.0]
    assert s['variations']['1']['episodes'] == 4
    md = markdown(summarise(rows, seeds=2), 'policy', 2, 5, per_task=True)
    assert '5 episode(s) per task and seed (its variations in turn).' in md


def test_episodes_per_task_replaces_episodes_and_is_checked_the_same(tmp_path):
    import pytest

    from gnfactor_bringup.evaluate_command import _parse, validate
    from gnfactor_bringup.sim_workers import UsageError

    def args(*argv):
        a = _parse(['--task', 'push_buttons', '--out', str(tmp_path / 'o'), *argv])
        validate(a)
        return a

    a = args('--episodes-per-task', '25', '--split', 'test')
    assert a.per_task and a.episodes == 25 and a.seed == 200_000
    assert not args('--episodes', '7').per_task
    with pytest.raises(SystemExit):  # one or the other, as argparse says
        _parse(['--task', 'push_buttons', '--out', 'o', '--episodes', '1',
                '--episodes-per-task', '2'])  # fmt: skip
    with pytest.raises(UsageError, match='--episodes-per-task must be >= 1, got 0'):
        args('--episodes-per-task', '0')
    with pytest.raises(UsageError, match='--episodes-per-task must be <= 1000'):
        args('--episodes-per-task', '1001')


def test_last_keyframe_stamp_is_the_stamp_of_the_episodes_last_keyframe():
    events = [
        {'event': 'started', 'episode': 3},
        {'event': 'keyframe', 'index': 0, 'stamp': [117, 240000000]},
        {'event': 'keyframe', 'index': 1, 'stamp': [122, 870000000]},
        {'event': 'finished', 'episode': 3, 'reason': 'instruction cleared'},
    ]
    assert last_keyframe_stamp(events) == (122, 870000000)
    assert last_keyframe_stamp(events[:2]) == (117, 240000000)
    assert last_keyframe_stamp(events[:1]) is None
    # A malformed stamp is no stamp to wait for (not an exception in the worker).
    assert last_keyframe_stamp([{'event': 'keyframe', 'stamp': [1.5, 'x']}]) is None
    assert last_keyframe_stamp([{'event': 'keyframe'}]) is None


class _Future:
    def __init__(self, answered: bool) -> None:
        self.answered = answered

    def done(self) -> bool:
        return self.answered


def _wait(predicate, timeout, what):
    from gnfactor_bringup.sim_workers import WaitTimeout

    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise WaitTimeout(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(0.001)


def test_a_lost_service_answer_is_asked_for_again():
    from gnfactor_bringup.sim_workers import WaitTimeout, resend_until_answered

    sent = []

    def send():  # the first two answers are lost (a response writer not yet matched)
        sent.append(_Future(answered=len(sent) >= 2))
        return sent[-1]

    future = resend_until_answered(_wait, send, 'the answer', 5.0, resend_period=0.05)
    assert future is sent[2] and len(sent) == 3
    t0 = time.monotonic()
    with pytest.raises(WaitTimeout, match='timed out after 0.2 s waiting for nothing'):
        resend_until_answered(_wait, lambda: _Future(False), 'nothing', 0.2, resend_period=0.05)
    assert time.monotonic() - t0 < 1.0
