"""The main job and the recipe behind its checkpoint, as a user runs them.

- `demo` runs one episode of the shipped checkpoint through sim + voxelizer + act + trajectory.
- The shipped checkpoint's recipe (collect -> train -> evaluate) reproduced at a tiny scale.
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from gnfactor_bringup.process_graph import executable_path

DOMAIN = os.environ.get('ROS_DOMAIN_ID', '0')


def run(package: str, command: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    exe = executable_path(package, command)
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize('task', ['push_buttons', 'open_drawer'])
def test_shipped_checkpoints_are_installed_and_valid(task):
    from gnfactor_bringup.graph import shipped_checkpoint
    from gnfactor_policy.checkpoint import load_model

    ckpt = shipped_checkpoint(task)
    _, cfg, manifest = load_model(ckpt)
    assert manifest['step'] > 0
    assert cfg.model.grid_size == 50 and cfg.name.startswith('sim50')  # the sim50 class
    size = sum(p.stat().st_size for p in ckpt.iterdir())
    assert size < 16 * 2**20, f'shipped checkpoint is {size / 2**20:.1f} MiB'
    # Its model card (rebuilt by scripts/shipped_cards.py) describes these weights and this task,
    # with the registry's exact instructions of the trained variations.
    from gnfactor_policy.card import config_sha256, read_card
    from xarm_sim_bridge.tasks import get_task

    card = read_card(ckpt, manifest['model_sha256'])
    assert card is not None and card.task_names() == [task]
    (trained,) = card.tasks
    assert card.instructions() == sorted(get_task(task).instruction(v) for v in trained.variations)
    assert card.config['sha256'] == config_sha256(cfg.to_dict())
    assert card.training['steps'] == manifest['step'] and card.evaluations
    assert (ckpt / 'README.md').read_text().startswith('# GNFactor checkpoint: sim50')


# The multi-task checkpoint's ten tasks (docs/model.md, "The multi-task checkpoint").
MULTITASK = [
    'open_drawer', 'turn_tap', 'slide_block', 'push_buttons', 'stack_blocks',
    'close_jar', 'meat_off_grill', 'put_in_drawer', 'drag_stick', 'sweep_to_dustpan',
]  # fmt: skip


def test_the_shipped_multitask_checkpoint_covers_the_ten_tasks_with_its_test_evaluation():
    from gnfactor_bringup.graph import shipped_checkpoint
    from gnfactor_policy.card import config_sha256, read_card
    from gnfactor_policy.checkpoint import load_model
    from xarm_sim_bridge.tasks import get_task

    ckpt = shipped_checkpoint('multitask')
    _, cfg, manifest = load_model(ckpt)
    assert cfg.model.grid_size == 50 and cfg.name.startswith('sim50') and cfg.field.enabled
    size = sum(p.stat().st_size for p in ckpt.iterdir())
    assert size < 16 * 2**20, f'shipped checkpoint is {size / 2**20:.1f} MiB'
    card = read_card(ckpt, manifest['model_sha256'])
    assert card is not None and card.task_names() == MULTITASK
    assert card.config['sha256'] == config_sha256(cfg.to_dict())
    assert card.training['steps'] == manifest['step'] == 10000
    for trained in card.tasks:  # 20 demonstrations per task: the first 20 variations at most
        task = get_task(trained.task)
        assert trained.demonstrations == 20
        assert trained.variations == list(range(min(20, task.variation_count()))), trained
        assert trained.instructions == sorted(task.instruction(v) for v in trained.variations)
    # Its Table 7 column: the test layouts (200000+), 25 episodes per task and seed, 3 seeds.
    (test,) = [e for e in card.evaluations if e.split == 'test']
    assert test.complete and test.tasks == MULTITASK and test.seeds == 3
    assert test.episodes_per_task_and_seed == 25 and test.seed_ranges[0] == [200000, 200024]
    assert all(test.summary[t]['all']['episodes'] == 75 for t in MULTITASK)


def test_demo_refuses_a_task_the_checkpoint_was_not_trained_on():
    from gnfactor_bringup.graph import shipped_checkpoint

    drawer = str(shipped_checkpoint('open_drawer'))
    r = run(
        'gnfactor_bringup', 'demo', '--task', 'stack_blocks', '--checkpoint', drawer, timeout=60
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "was not trained on 'stack_blocks'; its model card lists ['open_drawer']" in r.stderr


def test_demo_runs_one_policy_episode_and_writes_a_gif(tmp_path):
    out = tmp_path / 'demo'
    r = run('gnfactor_bringup', 'demo', '--out', str(out), timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'keyframe 0: TCP' in r.stdout
    assert (
        'demo: model card: sim50_gnfactor_no_diffusion_push160pool_counterpart_langgate_ft2k, '
        '2000 steps (initialised from sim50_gnfactor_no_diffusion_push160pool_10k at 10000 '
        'steps); trained on '
        'push_buttons (4 variations, 320 demos)' in r.stdout
    )
    assert 'episode outcome: ' in r.stdout
    doc = json.loads((out / 'results.json').read_text())
    assert doc['complete'] and doc['agent'] == 'policy' and len(doc['episodes']) == 1
    gifs = list((out / 'gifs').glob('*.gif'))
    assert len(gifs) == 1
    from PIL import Image

    with Image.open(gifs[0]) as gif:  # a loaded machine delivers fewer frames, never none
        assert gif.size == (128, 128) and gif.n_frames >= 5, (gif.size, gif.n_frames)
        total_ms = sum(gif.seek(i) or gif.info['duration'] for i in range(gif.n_frames))
    # It plays at the episode's pace whatever was lost: the frames span the simulated episode.
    assert total_ms >= 0.5 * 1000 * doc['episodes'][0]['sim_seconds'], total_ms


def test_recipe_collect_train_evaluate_at_tiny_scale(tmp_path):
    data, ckpt, evaluation = tmp_path / 'data', tmp_path / 'train', tmp_path / 'eval'
    r = run(
        'gnfactor_bringup',
        'collect',
        '--task',
        'open_drawer',
        '--variations',
        '0',
        '--episodes',
        '1',
        '--nerf-views',
        '2',
        '--domain-id',
        DOMAIN,
        '--out',
        str(data),
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    r = run(
        'gnfactor_policy',
        'train',
        '--config',
        'tiny',
        '--data',
        str(data),
        '--out',
        str(ckpt),
        '--iterations',
        '3',
        '--threads',
        '2',
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    checkpoints = sorted((ckpt / 'checkpoints').glob('step_*'))
    assert checkpoints and (checkpoints[-1] / 'manifest.json').is_file(), list(ckpt.rglob('*'))
    # train wrote the model card from the collect run: task, variation, seed, instruction, source.
    r = run('gnfactor_policy', 'inspect', '--checkpoint', str(checkpoints[-1]), '--json',
            timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    card = json.loads(r.stdout)
    (task,) = card['data']['tasks']
    assert task['task'] == 'open_drawer' and task['variations'] == [0] and task['seeds'] == [0]
    assert task['instructions'] == ['open the bottom drawer'] and task['demonstrations'] == 1
    assert task['sources'] == [f'collect {data} (seed 0)'] and card['training']['steps'] == 3
    r = run(
        'gnfactor_bringup',
        'evaluate',
        '--task',
        'open_drawer',
        '--variations',
        '0',
        '--episodes',
        '1',
        '--seeds',
        '1',
        '--agent',
        'policy',
        '--checkpoint',
        str(checkpoints[-1]),
        '--keyframe-budget',
        '1',
        '--domain-id',
        DOMAIN,
        '--record-card',
        '--split',
        'test',
        '--out',
        str(evaluation),
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert json.loads((evaluation / 'results.json').read_text())['complete']
    r = run('gnfactor_policy', 'inspect', '--checkpoint', str(checkpoints[-1]), timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert '## Evaluation (test layouts, ' in r.stdout and 'layout seeds 200000-200000' in r.stdout
    assert '| **open_drawer** | all |' in r.stdout and str(evaluation) in r.stdout


def test_demo_says_which_tasks_the_installed_checkpoints_cover():
    r = run('gnfactor_bringup', 'demo', '--task', 'kitchen_oven', timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert (
        f"no installed checkpoint was trained on 'kitchen_oven' (they cover {sorted(MULTITASK)})"
        ': give --checkpoint' in r.stderr
    )


def test_demo_runs_the_multitask_checkpoint_on_a_task_only_it_was_trained_on(tmp_path):
    """`demo --task T` takes the installed checkpoint whose card lists T: the multi-task one."""
    r = run('gnfactor_bringup', 'demo', '--task', 'turn_tap', '--out', str(tmp_path), timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert '/checkpoints/sim50_multitask' in r.stdout and 'keyframe 0: TCP' in r.stdout
    assert 'model card: sim50_gnfactor_no_diffusion, 10000 steps; trained on open_drawer' in (
        r.stdout
    )
    doc = json.loads((tmp_path / 'results.json').read_text())
    assert (
        doc['complete'] and len(doc['episodes']) == 1 and doc['episodes'][0]['task'] == 'turn_tap'
    )
