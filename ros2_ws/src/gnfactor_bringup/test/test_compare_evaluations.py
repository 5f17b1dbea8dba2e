"""compare_evaluations: two evaluate runs paired by layout, the exact McNemar test (no ROS)."""

import json

import pytest

from gnfactor_bringup.compare_evaluations import compare, failure_kinds, main


def _run(successes, pressed=None, seed0=100000):
    """Return an evaluate episodes list: push_buttons v1 on layouts seed0.., as given."""
    return [
        {
            'task': 'push_buttons',
            'variation': 1,
            'seed': seed0 + i,
            'instruction': 'push the lime button',
            'success': ok,
            'final_state': {'pressed': (pressed[i] if pressed else ['lime'] if ok else [])},
        }
        for i, ok in enumerate(successes)
    ]


def test_pairs_are_counted_by_layout_and_the_p_value_is_the_exact_binomial():
    # 10 layouts: 5 both, 4 only A, 0 only B, 1 neither -> p = 2 * 0.5**4 = 0.125.
    a = _run([True] * 9 + [False])
    b = _run([True] * 5 + [False] * 5)
    doc = compare(a, b)
    assert (doc['both'], doc['only_a'], doc['only_b'], doc['neither']) == (5, 4, 0, 1)
    assert doc['pairs'] == 10 and doc['unpaired'] == 0
    assert doc['a_rate_percent'] == 90.0 and doc['b_rate_percent'] == 50.0
    assert doc['mcnemar_p'] == pytest.approx(0.125)
    assert compare(b, a)['mcnemar_p'] == pytest.approx(0.125)
    # The same rates on other layouts are not pairs: the order of episodes does not matter,
    # the layout does.
    assert compare(a, list(reversed(a)))['only_a'] == 0
    big = compare(_run([True] * 30), _run([False] * 30))
    assert big['mcnemar_p'] < 1e-8


def test_layouts_only_one_run_has_are_left_out_and_none_shared_is_an_error():
    a = _run([True, False, True])
    b = _run([False, False, True, True, True])  # two layouts more
    doc = compare(a, b)
    assert doc['pairs'] == 3 and doc['unpaired'] == 2 and doc['only_a'] == 1
    # A layout run twice counts once, its last episode, in the pairs and in the failures.
    again = compare(a + _run([False]), b)
    assert again['pairs'] == 3 and again['only_a'] == 0 and again['neither'] == 2
    assert sum(again['failures']['a'].values()) == 2
    with pytest.raises(ValueError, match='share no layout'):
        compare(a, _run([True], seed0=200000))


def test_push_buttons_failures_are_told_apart_by_what_was_pressed():
    eps = _run(
        [False, False, False, True],
        pressed=[[], ['gray'], ['maroon'], ['lime']],
    )
    eps[1]['instruction'] = 'push the gray button'  # gray is another evaluated instruction
    assert failure_kinds(eps) == {'nothing': 1, 'other colour': 1, 'trained colour': 1}
    assert failure_kinds([{**eps[0], 'final_state': {'angles': [0.1]}}]) == {'failed': 1}


def test_the_command_prints_json_and_exits_2_on_files_that_are_not_results(tmp_path, capsys):
    for name, eps in (('a', _run([True, True, False])), ('b', _run([True, False, False]))):
        (tmp_path / name).mkdir()
        (tmp_path / name / 'results.json').write_text(json.dumps({'episodes': eps}))
    assert main([str(tmp_path / 'a'), str(tmp_path / 'b' / 'results.json')]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc['both'], doc['only_a'], doc['only_b'], doc['neither']) == (1, 1, 0, 1)
    (tmp_path / 'bad.json').write_text('{"summary": {}}')
    assert main([str(tmp_path / 'a'), str(tmp_path / 'bad.json')]) == 2
    assert 'no "episodes" list' in capsys.readouterr().err
    assert main([str(tmp_path / 'a'), str(tmp_path / 'missing')]) == 2
    assert 'not a readable evaluate results file' in capsys.readouterr().err
