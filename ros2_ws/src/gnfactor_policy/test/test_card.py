"""The model card: building it from episodes, files, checks, rendering, instruction matching."""

import json
from pathlib import Path

import pytest

from gnfactor_policy.card import (
    CardError,
    DataSource,
    ModelCard,
    TrainedInstructions,
    add_evaluation,
    config_sha256,
    evaluation_from_results,
    normalize_instruction,
    read_card,
    summary,
    tasks_from_episodes,
    unknowns_of,
    write_card,
)
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.inspect_model import main as inspect_main

EPISODES = [
    {'task': 'push_buttons', 'variation': 3, 'seed': 5, 'instruction': 'push the gray button',
     'bag': '/d/a/ep0'},
    {'task': 'push_buttons', 'variation': 1, 'seed': 2, 'instruction': 'push the lime button',
     'bag': '/d/a/ep1'},
    {'task': 'push_buttons', 'variation': 1, 'seed': 9, 'instruction': 'push the lime button',
     'bag': '/d/b/ep2'},
    {'task': 'open_drawer', 'variation': 0, 'seed': 1, 'instruction': 'open the bottom drawer',
     'bag': '/d/b/ep3'},
    {'instruction': 'wipe the table', 'bag': '/d/t/ep4'},  # a teleop bag without task or seed
]  # fmt: skip
LABELS = {'/d/a/ep0': 'collect a', '/d/a/ep1': 'collect a', '/d/b/ep2': 'bags b'}

RESULTS = {
    'agent': 'policy',
    'seeds': 2,
    'episodes_per_variation_and_seed': 3,
    'first_seed': 100000,
    'seed_stride': 1000,
    'keyframe_budget': 8,
    'complete': True,
    'summary': {
        'push_buttons': {
            'all': {'per_seed': [50.0, 100.0], 'mean': 75.0, 'std': 25.0, 'episodes': 6},
            'variations': {
                '1': {
                    'instruction': 'push the lime button',
                    'per_seed': [50.0, 100.0],
                    'mean': 75.0,
                    'std': 25.0,
                    'episodes': 6,
                }
            },
        }
    },
}


def make_card() -> ModelCard:
    tasks = tasks_from_episodes(EPISODES, LABELS)
    return ModelCard(
        model_sha256='ab' * 32,
        config={'name': 'tiny', 'sha256': 'cd' * 32},
        training={'steps': 40, 'wall_seconds': 90.0, 'language_encoder': 'hash'},
        data={'episodes': len(EPISODES), 'tasks': [t.__dict__ for t in tasks], 'sources': []},
        unknown=unknowns_of(EPISODES),
    )


def test_episodes_are_grouped_by_task_with_exact_instructions_counts_and_seeds():
    tasks = {t.task: t for t in tasks_from_episodes(EPISODES, LABELS)}
    assert list(tasks) == ['push_buttons', 'open_drawer', 'unknown']
    pb = tasks['push_buttons']
    assert pb.variations == [1, 3] and pb.demonstrations == 3 and pb.seeds == [2, 5, 9]
    assert pb.instructions == ['push the gray button', 'push the lime button']
    assert pb.sources == ['collect a', 'bags b']
    assert tasks['unknown'].instructions == ['wipe the table'] and tasks['unknown'].seeds == []
    # What the teleop bag does not say is said.
    unknown = unknowns_of(EPISODES)
    assert any('task of 1 of 5' in u for u in unknown), unknown
    assert any('layout seed of 1 of 5' in u for u in unknown), unknown


def test_a_card_round_trips_through_its_files_and_renders(tmp_path):
    card = make_card()
    write_card(tmp_path, card)
    back = read_card(tmp_path, 'ab' * 32)
    assert back == card
    assert back.instructions() == [
        'open the bottom drawer',
        'push the gray button',
        'push the lime button',
        'wipe the table',
    ]
    readme = (tmp_path / 'README.md').read_text()
    assert '| push_buttons | 1, 3 | 3 | 2-9 (3) | collect a; bags b |' in readme
    assert '- "push the lime button"' in readme and '## Not known' in readme
    assert 'not evaluated' in summary(card)


def test_no_card_is_none_and_a_bad_card_says_what_is_wrong(tmp_path):
    assert read_card(tmp_path) is None
    (tmp_path / 'card.json').write_text('{not json')
    with pytest.raises(CardError, match='not readable JSON'):
        read_card(tmp_path)
    (tmp_path / 'card.json').write_text(json.dumps({'format': 'other/1'}))
    with pytest.raises(CardError, match="format 'other/1'"):
        read_card(tmp_path)
    (tmp_path / 'card.json').write_text(json.dumps({'format': 'gnfactor-card/1', 'colour': 1}))
    with pytest.raises(CardError, match='unknown keys'):
        read_card(tmp_path)
    write_card(tmp_path, make_card())
    with pytest.raises(CardError, match='belongs to another checkpoint'):
        read_card(tmp_path, 'ef' * 32)


def test_an_evaluation_is_recorded_with_its_layout_seed_ranges(tmp_path):
    ev = evaluation_from_results(RESULTS, '/eval/results.json', 'test', date='2026-12-20')
    assert ev.seed_ranges == [[100000, 100002], [101000, 101002]] and ev.keyframe_budget == 8
    with pytest.raises(CardError, match='no card to record into'):
        add_evaluation(tmp_path, ev)
    write_card(tmp_path, make_card())
    add_evaluation(tmp_path, ev)
    add_evaluation(tmp_path, evaluation_from_results(RESULTS, split='validation', date='x'))
    card = read_card(tmp_path)
    assert [e.split for e in card.evaluations] == ['test', 'validation']
    assert card.evaluations[0] == ev
    assert 'validation success push_buttons 75.0 +- 25.0 %' in summary(card)
    readme = (tmp_path / 'README.md').read_text()
    assert '## Evaluation (test layouts, 2026-12-20)' in readme
    assert 'layout seeds 100000-100002, 101000-101002' in readme
    assert '| **push_buttons** | all | **75.0 +- 25.0 %** | 50, 100 | 6 |' in readme


def test_a_per_task_evaluation_keeps_its_episode_count_per_task(tmp_path):
    # evaluate --episodes-per-task 25: seed group s ran layouts first + 1000 s + [0, 24].
    doc = dict(RESULTS, episodes_per_variation_and_seed=None, episodes_per_task_and_seed=25)
    ev = evaluation_from_results(doc, split='test', date='2026-12-21')
    assert ev.episodes_per_task_and_seed == 25 and ev.episodes_per_variation_and_seed is None
    assert ev.seed_ranges == [[100000, 100024], [101000, 101024]]
    write_card(tmp_path, make_card())
    add_evaluation(tmp_path, ev)
    assert read_card(tmp_path).evaluations == [ev]
    readme = (tmp_path / 'README.md').read_text()
    assert '2 seed(s) x 25 episode(s) per task (variations in turn); layout seeds' in readme


def test_instructions_match_up_to_case_spaces_and_a_final_stop():
    trained = TrainedInstructions(['push the lime button', 'push the gray button'])
    assert normalize_instruction('  Push  the LIME button. ') == 'push the lime button'
    assert trained.known('Push the lime button.') and trained.known('push the gray button')
    assert not trained.known('push the red button')
    assert trained.nearest('push the lime buton')[0] == 'push the lime button'
    assert trained.nearest('push the grey button', n=1) == ['push the gray button']
    assert len(trained.nearest('open the drawer')) == 2  # always the nearest, however far


def test_config_hash_survives_the_yaml_round_trip_and_sees_a_changed_setting(tmp_path):
    cfg = GNFactorConfig.from_yaml('tiny')
    cfg.to_yaml(tmp_path / 'config.yaml')
    again = GNFactorConfig.from_yaml(tmp_path / 'config.yaml')
    assert config_sha256(again.to_dict()) == config_sha256(cfg.to_dict())
    again.train.lr *= 2
    assert config_sha256(again.to_dict()) != config_sha256(cfg.to_dict())


def test_settings_added_later_leave_the_hash_of_older_configs_alone():
    cfg = GNFactorConfig.from_yaml('tiny').to_dict()
    older = {k: dict(v) if isinstance(v, dict) else v for k, v in cfg.items()}
    for key in ('lang_latents', 'lang_film', 'lang_match', 'lang_gate'):
        del older['model'][key]  # a config written before the setting existed
    del older['train']['train_only']
    del older['train']['task_weights']
    assert config_sha256(cfg) == config_sha256(older)
    assert 'lang_film' in cfg['model']  # the caller's dict is not changed
    cfg['model']['lang_film'] = True
    assert config_sha256(cfg) != config_sha256(older)


@pytest.mark.parametrize(
    'name', sorted(p.name for p in (Path(__file__).parents[1] / 'checkpoints').iterdir())
)
def test_every_shipped_cards_config_hash_is_that_of_its_config_as_read_today(name):
    """A setting added to the config classes must leave every shipped config's hash alone."""
    ckpt = Path(__file__).parents[1] / 'checkpoints' / name
    card = json.loads((ckpt / 'card.json').read_text())
    cfg = GNFactorConfig.from_yaml(ckpt / 'config.yaml')
    assert card['config']['sha256'] == config_sha256(cfg.to_dict()), (
        'a new setting changed what a saved config means or hashes to: give it the value older '
        'configs were trained with as its default, or add it to HASH_NEUTRAL_DEFAULTS'
    )


def test_data_source_label_names_kind_path_and_seed():
    assert DataSource('collect', 'data/x', 3, {'seed': 7}).label() == 'collect data/x (seed 7)'
    assert DataSource('bags', 'teleop/').label() == 'bags teleop/'


def test_inspect_prints_the_card_or_says_there_is_none(tmp_path, capsys):
    (tmp_path / 'manifest.json').write_text(
        json.dumps({'step': 40, 'model_sha256': 'ab' * 32, 'language_encoder': 'hash'})
    )
    assert inspect_main(['--checkpoint', str(tmp_path)]) == 1
    assert 'has no card.json' in capsys.readouterr().err
    write_card(tmp_path, make_card())
    assert inspect_main(['--checkpoint', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith('# GNFactor checkpoint: tiny, 40 steps') and 'wipe the table' in out
    assert inspect_main(['--checkpoint', str(tmp_path), '--json']) == 0
    assert ModelCard.from_dict(json.loads(capsys.readouterr().out)) == make_card()
    # A card copied beside other weights is refused.
    (tmp_path / 'manifest.json').write_text(json.dumps({'step': 1, 'model_sha256': 'ef' * 32}))
    assert inspect_main(['--checkpoint', str(tmp_path)]) == 1
    assert 'belongs to another checkpoint' in capsys.readouterr().err


def test_a_multi_task_evaluation_keeps_each_tasks_keyframe_budget(tmp_path):
    budgets = {'push_buttons': 8, 'stack_blocks': 20}
    ev = evaluation_from_results({**RESULTS, 'keyframe_budget': budgets}, split='test', date='x')
    assert ev.keyframe_budget == budgets
    write_card(tmp_path, make_card())
    add_evaluation(tmp_path, ev)
    assert read_card(tmp_path).evaluations[0].keyframe_budget == budgets
    readme = (tmp_path / 'README.md').read_text()
    assert 'keyframe budgets push_buttons 8, stack_blocks 20' in readme
