"""Layout seed ranges: collect stays on the train layouts, evaluate on the split it names."""

import pytest

from gnfactor_bringup import collect_command, evaluate_command
from gnfactor_bringup.graph import shipped_checkpoint
from gnfactor_bringup.layout_splits import SPLITS, check_split, split_of, splits_of
from gnfactor_bringup.sim_workers import UsageError


def test_the_ranges_are_disjoint_and_every_seed_has_one_split():
    assert [split_of(s) for s in (0, 99_999, 100_000, 199_999, 200_000, 299_999, 300_000)] == [
        'train', 'train', 'validation', 'validation', 'test', 'test', 'other'
    ]  # fmt: skip
    assert splits_of([5, 200_001, 7, 100_000]) == ['train', 'validation', 'test']
    highs = [high for _, high in SPLITS.values()]
    assert [low for low, _ in SPLITS.values()][1:] == highs[:-1]
    check_split('test', [200_000, 202_006], 'x')
    with pytest.raises(ValueError, match=r'x: layout seeds 199999..199999 \(1 of 2\) are outside '
                       r'the test range \[200000, 300000\)'):  # fmt: skip
        check_split('test', [199_999, 200_000], 'x')


def _evaluate(tmp_path, *argv):
    args = evaluate_command._parse(
        ['--task', 'push_buttons', '--episodes', '7', '--out', str(tmp_path / 'o'), *argv]
    )
    evaluate_command.validate(args)
    return args


def test_evaluate_starts_at_the_split_and_refuses_seeds_outside_it(tmp_path):
    assert _evaluate(tmp_path).seed == 100_000  # validation: where choices are made
    assert _evaluate(tmp_path, '--split', 'test').seed == 200_000
    assert _evaluate(tmp_path, '--split', 'validation').seed == 100_000
    assert _evaluate(tmp_path, '--seed', '0').seed == 0  # no --split: any layouts, said in results
    with pytest.raises(UsageError, match='outside the test range'):
        _evaluate(tmp_path, '--split', 'test', '--seed', '100000')
    # The last seed group must fit too: 3 seeds from 198000 reach 200006.
    with pytest.raises(UsageError, match=r'layout seeds 200000..200006 \(7 of 21\)'):
        _evaluate(tmp_path, '--split', 'validation', '--seed', '198000', '--seeds', '3')
    with pytest.raises(UsageError, match='--episodes must be <= 1000'):
        _evaluate(tmp_path, '--episodes', '1001')
    shipped = str(shipped_checkpoint('push_buttons'))
    policy = ('--agent', 'policy', '--checkpoint', shipped, '--record-card')
    with pytest.raises(UsageError, match='--record-card needs --split validation'):
        _evaluate(tmp_path, *policy)
    with pytest.raises(UsageError, match='--record-card needs --split validation'):
        _evaluate(tmp_path, *policy, '--split', 'train', '--seed', '0')


def test_collect_refuses_layouts_beyond_the_train_range(tmp_path):
    def validate(*argv):
        args = collect_command._parse(
            ['--task', 'push_buttons', '--out', str(tmp_path / 'c'), *argv]
        )
        return collect_command.validate(args)

    validate('--episodes', '20', '--seed', '99960')  # 20 + 20 replacements: 99960..99999
    with pytest.raises(UsageError, match='collect .with its replacements.: layout seeds 100000'):
        validate('--episodes', '20', '--seed', '99961')
    validate('--episodes', '20', '--seed', '99970', '--max-replacements', '10')
    with pytest.raises(UsageError, match='outside the train range'):
        validate('--episodes', '1', '--seed', '100000')
