import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as tmp_mp

from gnfactor_policy.card import INSTRUCTION_IGNORED_BELOW, read_card
from gnfactor_policy.checkpoint import load_model
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.data import build_cache
from gnfactor_policy.model import GNFactorModel
from gnfactor_policy.train import (
    EXIT_STOPPED,
    initial_weights,
    latest_checkpoint,
    perception_voxelizer,
    train,
)
from gnfactor_policy.train import main as train_main

from synthetic import synthetic_episode, tiny_vae_dir


def _setup(tmp_path, iterations=4):
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train'].update(
        iterations=iterations, checkpoint_every=2, log_every=1, image_every=2, batch_size=2
    )
    cfg = GNFactorConfig.from_dict(d)
    build_cache([synthetic_episode(seed=0)], str(tmp_path / 'cache'), cfg, progress=False)
    return cfg, perception_voxelizer(cfg)


def test_training_writes_checkpoints_images_scalars_and_resumes(tmp_path, caplog):
    cfg, vox = _setup(tmp_path)
    out = tmp_path / 'run'
    losses = train(
        cfg, str(tmp_path / 'cache'), str(out), vox, iterations=2, device='cpu', progress=False
    )
    assert {'trans', 'rot', 'grip', 'coll', 'rgb', 'total'} <= set(losses) and 'feat' not in losses
    assert all(np.isfinite(v) for v in losses.values())
    assert 'feature loss is switched off' in caplog.text
    assert latest_checkpoint(out).name == 'step_0000002'
    assert {p.name for p in (out / 'images').iterdir()} >= {
        'step_0000002_rgb.png',
        'step_0000002_feat.png',
        'step_0000002_gt.png',
        'step_0000002_depth.png',
    }
    assert any(p.name.startswith('events.out.tfevents') for p in (out / 'tb').iterdir())
    train(cfg, str(tmp_path / 'cache'), str(out), vox, iterations=4, device='cpu', progress=False)
    assert latest_checkpoint(out).name == 'step_0000004'
    model, cfg2, manifest = load_model(latest_checkpoint(out))
    assert manifest['step'] == 4 and cfg2.data.episode_length == 25
    # An --iterations override is what the saved configs record, not the YAML's value.
    train(cfg, str(tmp_path / 'cache'), str(out), vox, iterations=6, device='cpu', progress=False)
    assert load_model(latest_checkpoint(out))[1].train.iterations == 6 and cfg.train.iterations == 4
    assert GNFactorConfig.from_yaml(out / 'config.yaml').train.iterations == 6


def test_every_checkpoint_has_a_card_of_its_data_and_run(tmp_path, caplog):
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train'].update(iterations=2, checkpoint_every=2, log_every=1, image_every=100)
    cfg = GNFactorConfig.from_dict(d)
    eps = [synthetic_episode(seed=s, instruction=f'lift block {s}') for s in (0, 1)]
    for s, ep in enumerate(eps):
        ep.info = {'task': 'lift', 'variation': s, 'seed': 40 + s, 'bag': f'/bags/ep{s}'}
    build_cache(eps, str(tmp_path / 'cache'), cfg, progress=False)
    out = tmp_path / 'run'
    vox = perception_voxelizer(cfg)
    train(cfg, str(tmp_path / 'cache'), str(out), vox, iterations=2, device='cpu', progress=False,
          command='train --config tiny')  # fmt: skip
    ck = latest_checkpoint(out)
    _, _, manifest = load_model(ck)
    card = read_card(ck, manifest['model_sha256'])
    assert card.model_sha256 == manifest['model_sha256']
    assert card.training['steps'] == 2 and card.training['command'] == 'train --config tiny'
    assert card.training['machine']['device'] == 'cpu' and card.training['feature_loss'] is False
    assert card.config['name'] == 'tiny' and card.data['episodes'] == 2
    (task,) = card.tasks
    assert (task.task, task.variations, task.seeds) == ('lift', [0, 1], [40, 41])
    assert task.instructions == ['lift block 0', 'lift block 1'] and task.demonstrations == 2
    assert 'the training sources' in ' '.join(card.unknown)  # a cache was given, not episodes
    assert (ck / 'README.md').read_text().startswith('# GNFactor checkpoint: tiny, 2 steps')
    # The language check at the checkpoint: both of the task's instructions, the batch's first.
    check = card.training['instruction_check']
    assert sorted(check['instructions']) == ['lift block 0', 'lift block 1']
    assert check['max_logit_change'] > 0.0  # a random tiny model reads the words a little
    assert 0.0 <= check['target_shift'] <= 1.0
    warned = 'the policy ignores its instruction' in caplog.text  # the log says what the card does
    assert warned == (check['target_shift'] < INSTRUCTION_IGNORED_BELOW)
    assert 'instruction check: 2 instructions' in (ck / 'README.md').read_text()
    first_wall = card.training['wall_seconds']
    train(cfg, str(tmp_path / 'cache'), str(out), vox, iterations=4, device='cpu', progress=False)
    resumed = read_card(latest_checkpoint(out))
    assert resumed.training['steps'] == 4 and resumed.training['wall_seconds'] > first_wall


def test_the_language_check_compares_the_instructions_of_the_samples_task():
    from gnfactor_policy.train import INSTRUCTION_CHECK_MAX, instructions_to_compare

    eps = [{'task': 'push', 'instruction': f'push {c}'} for c in 'dcba'] + [
        {'task': 'lift', 'instruction': 'lift a'},
        {'task': 'push', 'instruction': 'push c'},  # a second demonstration of one instruction
    ]
    assert instructions_to_compare(eps, 'push c') == ['push c', 'push a', 'push b', 'push d']
    assert instructions_to_compare(eps, 'lift a') == ['lift a']  # one instruction: no check
    old = [{'instruction': 'x'}, {'instruction': 'y'}]  # shards without a task: all of them
    assert instructions_to_compare(old, 'y') == ['y', 'x']
    many = [{'task': 't', 'instruction': f'i{k:02d}'} for k in range(20)]
    assert len(instructions_to_compare(many, 'i19')) == INSTRUCTION_CHECK_MAX


def test_a_policy_that_ignores_its_instruction_is_flagged_in_its_card():
    from gnfactor_policy.card import ModelCard, render_markdown
    from gnfactor_policy.language import build_language_encoder
    from gnfactor_policy.model import GNFactorModel
    from gnfactor_policy.train import instruction_check

    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    enc = build_language_encoder(cfg.language)
    model = GNFactorModel(cfg, lang_width=enc.width, with_field=False)
    g = cfg.model.grid_size
    tensors = {'voxels': torch.rand(2, 10, g, g, g) * 2 - 1, 'proprio': torch.rand(2, 4)}
    words = ['push the red button', 'push the blue button']
    read = instruction_check(model, tensors, words, enc)
    assert read['max_logit_change'] > 0.0 and read['instructions'] == words
    assert read['target_shift'] > 0.0
    assert instruction_check(model, tensors, words[:1], enc) is None
    with torch.no_grad():
        model.policy.lang_proj.weight.zero_()
    check = instruction_check(model, tensors, words, enc)
    assert check == {'max_logit_change': 0.0, 'target_shift': 0.0, 'instructions': words}
    text = render_markdown(ModelCard(training={'instruction_check': check}))
    assert 'the policy ignores its instruction' in text
    reads = {'max_logit_change': 5.0, 'target_shift': 0.9, 'instructions': words}
    assert 'ignores' not in render_markdown(ModelCard(training={'instruction_check': reads}))


def _teacher_config(tmp_path, path, iterations=40):
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['teacher'].update(kind='sd_vae', path=str(path), image_size=32)
    d['field'].update(feature_dim=16, lambda_feat=1.0)
    d['train'].update(
        iterations=iterations, checkpoint_every=iterations, log_every=1, image_every=1000, lr=3e-3
    )
    cfg_file = tmp_path / 'teacher.yaml'
    GNFactorConfig.from_dict(d).to_yaml(cfg_file)
    return cfg_file


def test_the_train_command_distils_the_configured_teacher(tmp_path):
    cfg_file = _teacher_config(tmp_path, tiny_vae_dir(tmp_path / 'sd'))
    cfg = GNFactorConfig.from_yaml(cfg_file)
    build_cache([synthetic_episode(seed=0)], str(tmp_path / 'cache'), cfg, progress=False)
    out = tmp_path / 'run'
    args = ['--config', str(cfg_file), '--data', str(tmp_path / 'cache'), '--out', str(out)]
    assert train_main(args) == 0
    rows = [json.loads(line) for line in (out / 'losses.jsonl').read_text().splitlines()]
    assert len(rows) == 40 and all('feat' in r and np.isfinite(r['feat']) for r in rows)
    first, last = np.mean([r['feat'] for r in rows[:8]]), np.mean([r['feat'] for r in rows[-8:]])
    assert last < 0.8 * first, (first, last)
    # The cache now holds the teacher's features; the card says the loss was on.
    manifest = json.loads((tmp_path / 'cache' / 'manifest.json').read_text())
    assert manifest['teacher'].startswith('sd_vae:')
    assert read_card(latest_checkpoint(out)).training['feature_loss'] is True


def test_a_missing_or_broken_teacher_stops_train_with_the_reason(tmp_path, capsys):
    for name, path in (('missing', tmp_path / 'nothing'), ('broken', tmp_path / 'broken')):
        if name == 'broken':
            (path / 'vae').mkdir(parents=True)
            (path / 'vae' / 'config.json').write_text('{"_class_name": "AutoencoderKL"}')
        cfg_file = _teacher_config(tmp_path, path)
        out = tmp_path / f'run_{name}'
        args = ['--config', str(cfg_file), '--data', str(tmp_path / 'x'), '--out', str(out)]
        assert train_main(args) == 2, name
        err = capsys.readouterr().err
        assert 'train: error: teacher.kind sd_vae with teacher.path' in err, err
        assert 'cannot load the teacher' in err and not out.exists()
    # train() itself refuses a cache without the configured teacher's features.
    cfg = GNFactorConfig.from_yaml(_teacher_config(tmp_path, tmp_path / 'nothing'))
    build_cache([synthetic_episode(seed=0)], str(tmp_path / 'cache'), cfg, progress=False)
    with pytest.raises(ValueError, match='holds no teacher features'):
        train(cfg, str(tmp_path / 'cache'), str(tmp_path / 'r'), perception_voxelizer(cfg))


def _ddp_worker(rank, world, port, cache, out, cfg_dict):
    os.environ.update(
        RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_RANK=str(rank),
        MASTER_ADDR='127.0.0.1',
        MASTER_PORT=str(port),
    )
    torch.set_num_threads(1)
    cfg = GNFactorConfig.from_dict(cfg_dict)
    train(cfg, cache, out, perception_voxelizer(cfg), iterations=2, device='cpu', progress=False)
    torch.distributed.destroy_process_group()


def test_ddp_gloo_two_processes(tmp_path):
    cfg, _ = _setup(tmp_path, iterations=2)
    d = cfg.to_dict()
    d['field']['enabled'] = False
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    tmp_mp.spawn(
        _ddp_worker, args=(2, port, str(tmp_path / 'cache'), str(tmp_path / 'ddp'), d), nprocs=2
    )
    assert latest_checkpoint(tmp_path / 'ddp').name == 'step_0000002'


def test_lr_schedule_constant_warmup_and_cosine():
    from gnfactor_policy.config import TrainConfig
    from gnfactor_policy.train import lr_at

    const = TrainConfig(lr=1e-3, iterations=100)
    assert [lr_at(s, const) for s in (0, 50, 99)] == [1e-3, 1e-3, 1e-3]
    cos = TrainConfig(
        lr=1e-3, iterations=110, lr_schedule='cosine', warmup_steps=10, lr_min_fraction=0.1
    )
    assert np.isclose(lr_at(0, cos), 1e-4) and np.isclose(lr_at(9, cos), 1e-3)  # linear warm-up
    assert np.isclose(lr_at(10, cos), 1e-3)
    assert np.isclose(lr_at(60, cos), 1e-3 * (0.1 + 0.9 * 0.5))  # half way down the cosine
    assert np.isclose(lr_at(110, cos), 1e-4) and np.isclose(
        lr_at(500, cos), 1e-4
    )  # floor after the end
    decay = [lr_at(s, cos) for s in range(10, 111)]
    assert all(a >= b for a, b in zip(decay, decay[1:]))
    # --iterations overrides where the cosine ends.
    assert np.isclose(
        lr_at(60, cos, iterations=210), 1e-3 * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * 0.25)))
    )


def test_bad_schedule_is_refused_with_the_key():
    import pytest

    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train']['lr_schedule'] = 'linear'
    with pytest.raises(ValueError, match='train.lr_schedule'):
        GNFactorConfig.from_dict(d)


def test_channels_last_training_step_matches_contiguous(tmp_path):
    """The channels-last policy layout (training default) gives the same losses and gradients."""
    from gnfactor_policy.data import SampleCache
    from gnfactor_policy.language import build_language_encoder
    from gnfactor_policy.model import GNFactorModel
    from gnfactor_policy.train import TrainStep, collate

    cfg, vox = _setup(tmp_path)
    ds = SampleCache(str(tmp_path / 'cache'), cfg, vox)
    np.random.seed(0)
    batch = collate([ds[0], ds[1]])
    batch['lang'] = build_language_encoder(cfg.language).encode(batch['instruction'])
    torch.manual_seed(0)
    model = GNFactorModel(cfg, lang_width=cfg.language.width).eval()  # eval: no dropout
    results = []
    for fmt in (torch.contiguous_format, torch.channels_last_3d):
        model.policy.to(memory_format=fmt)
        b = dict(batch, voxels=batch['voxels'].contiguous(memory_format=fmt))
        model.zero_grad()
        losses = TrainStep(model)(b, None)
        losses['total'].backward()
        results.append(
            (
                float(losses['total']),
                [p.grad.clone() for p in model.policy.parameters() if p.grad is not None],
            )
        )
    assert np.isclose(results[0][0], results[1][0], rtol=1e-5)
    assert len(results[0][1]) == len(results[1][1]) > 10
    for a, b in zip(results[0][1], results[1][1]):
        assert torch.allclose(a, b, rtol=1e-3, atol=1e-5)


def test_keyframe_balanced_sampling_draws_each_keyframe_number_equally():
    from gnfactor_policy.train import PositionSampler, keyframe_balanced_weights

    kf = [0] * 2 + [1] * 10 + [2] * 28  # the first keyframe is rare, as in collected demonstrations
    w = keyframe_balanced_weights(kf)
    assert np.allclose([w[np.asarray(kf) == k].sum() for k in (0, 1, 2)], 1.0)
    it = iter(PositionSampler(len(kf), 0, w, chunk=100))
    drawn = np.asarray([kf[next(it)] for _ in range(6000)])  # crosses many chunks
    shares = np.bincount(drawn, minlength=3) / len(drawn)
    assert np.all(np.abs(shares - 1 / 3) < 0.03), shares
    uniform = np.bincount(np.asarray(kf)[torch.randint(0, 40, (6000,)).numpy()], minlength=3) / 6000
    assert uniform[0] < 0.1  # what uniform sampling gives the first keyframe (2 of 40 samples)


def test_task_uniform_sampling_draws_each_task_by_its_weight():
    from gnfactor_policy.train import PositionSampler, task_uniform_weights

    # A 2-keyframe task beside a 20-keyframe one: uniform sampling gives the short one 5 %.
    tasks = ['turn_tap'] * 10 + ['stack_blocks'] * 190
    for task_weights, want in (({}, 0.5), ({'turn_tap': 3}, 0.75), ({'stack_blocks': 4.0}, 0.2)):
        w, shares = task_uniform_weights(tasks, task_weights)
        assert shares['turn_tap'] == pytest.approx(want)
        it = iter(PositionSampler(len(tasks), 0, w, chunk=100))
        drawn = np.asarray([tasks[next(it)] == 'turn_tap' for _ in range(6000)])
        assert abs(drawn.mean() - want) < 0.03, (task_weights, drawn.mean())
        # every sample of a task alike: the first and last turn_tap sample are drawn as often
        assert w[0] == w[9] and w[10] == w[199]
    uniform = np.mean([tasks[i] == 'turn_tap' for i in torch.randint(0, 200, (6000,)).tolist()])
    assert uniform < 0.1  # what uniform sampling gives it (the test can fail)
    # One task: the very draws of uniform sampling (None), whatever its weight.
    assert task_uniform_weights(['push_buttons'] * 5, {'push_buttons': 2})[0] is None
    with pytest.raises(ValueError, match=r"names \['push_button'\]: not a task of the data"):
        task_uniform_weights(tasks, {'push_button': 9})


def test_train_draws_a_multi_task_cache_by_task(tmp_path, caplog):
    """Training reads each cached sample's task and weights the draws by it (and says so)."""
    import logging

    cfg = GNFactorConfig.from_yaml('tiny')
    short, long_ = synthetic_episode(seed=0, n=14), synthetic_episode(seed=1)
    short.info, long_.info = {'task': 'turn_tap'}, {'task': 'stack_blocks'}
    build_cache([short, long_], str(tmp_path / 'cache'), cfg, progress=False)
    from gnfactor_policy.data import SampleCache

    tasks = SampleCache(str(tmp_path / 'cache'), cfg, perception_voxelizer(cfg)).task_names()
    assert set(tasks) == {'turn_tap', 'stack_blocks'} and tasks.count('turn_tap') < len(tasks) / 3
    d = cfg.to_dict()
    d['train']['task_weights'] = {'turn_tap': 3}
    cfg = GNFactorConfig.from_dict(d)
    with caplog.at_level(logging.INFO):
        train(cfg, str(tmp_path / 'cache'), str(tmp_path / 'run'), perception_voxelizer(cfg),
              iterations=1, device='cpu', progress=False)  # fmt: skip
    assert 'stack_blocks 25.0 %, turn_tap 75.0 %' in caplog.text
    saved = GNFactorConfig.from_yaml(tmp_path / 'run' / 'config.yaml').train
    assert (saved.sampling, saved.task_weights) == ('task_uniform', {'turn_tap': 3})
    d['train']['task_weights'] = {'open_drawer': 3}
    with pytest.raises(ValueError, match='open_drawer'):
        train(GNFactorConfig.from_dict(d), str(tmp_path / 'cache'), str(tmp_path / 'bad'),
              perception_voxelizer(cfg), iterations=1, device='cpu', progress=False)  # fmt: skip


def test_the_sampler_resumes_at_any_position_with_the_same_indices():
    from gnfactor_policy.train import PositionSampler

    for weights in (None, np.arange(1, 41, dtype=float)):
        whole = iter(PositionSampler(40, 7, weights, chunk=16))
        ref = [next(whole) for _ in range(100)]
        for start in (0, 5, 16, 37):
            it = iter(PositionSampler(40, 7, weights, start=start, chunk=16))
            assert [next(it) for _ in range(100 - start)] == ref[start:], (weights, start)
        other = iter(PositionSampler(40, 8, weights, chunk=16))
        assert [next(other) for _ in range(100)] != ref  # another seed, other draws


def test_n_steps_then_a_resume_for_m_equal_n_plus_m_in_one_go(tmp_path):
    """Stopped at step 3 and resumed to 7 gives the weights and losses of 7 steps in one go.

    Augmentation, dropout, stratified rays, view picks and keyframe-balanced sampling are all on.
    """
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train'].update(
        iterations=7, checkpoint_every=100, log_every=1, image_every=100, batch_size=2,
        augment=True, sampling='keyframe_balanced', lr_schedule='cosine', warmup_steps=2,
    )  # fmt: skip
    d['model']['attn_dropout'] = 0.1
    cfg = GNFactorConfig.from_dict(d)
    eps = [synthetic_episode(seed=s) for s in (0, 1)]
    build_cache(eps, str(tmp_path / 'cache'), cfg, progress=False)
    vox = perception_voxelizer(cfg)
    cache = str(tmp_path / 'cache')
    torch.manual_seed(123)  # whatever ran before: train seeds itself
    train(cfg, cache, str(tmp_path / 'whole'), vox, device='cpu', progress=False)
    train(cfg, cache, str(tmp_path / 'split'), vox, device='cpu', progress=False, stop_at=3)
    assert latest_checkpoint(tmp_path / 'split').name == 'step_0000003'
    torch.manual_seed(456)
    train(cfg, cache, str(tmp_path / 'split'), vox, device='cpu', progress=False, resume='required')
    a = load_model(latest_checkpoint(tmp_path / 'whole'), with_field=True)[0].state_dict()
    b = load_model(latest_checkpoint(tmp_path / 'split'), with_field=True)[0].state_dict()
    assert latest_checkpoint(tmp_path / 'split').name == 'step_0000007'
    assert set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a), [
        k for k in a if not torch.equal(a[k], b[k])
    ][:5]
    rows = [
        [json.loads(x) for x in (tmp_path / r / 'losses.jsonl').read_text().splitlines()]
        for r in ('whole', 'split')
    ]
    assert rows[0] == rows[1] and [r['step'] for r in rows[1]] == list(range(1, 8))
    # Without the restored state the continuation differs (the test can fail).
    train(cfg, cache, str(tmp_path / 'fresh'), vox, device='cpu', progress=False, stop_at=3)
    (latest_checkpoint(tmp_path / 'fresh') / 'trainer.json').write_text(
        json.dumps({k: v for k, v in json.loads(
            (latest_checkpoint(tmp_path / 'fresh') / 'trainer.json').read_text()).items()
            if k != 'rng'})
    )  # fmt: skip
    train(cfg, cache, str(tmp_path / 'fresh'), vox, device='cpu', progress=False)
    c = load_model(latest_checkpoint(tmp_path / 'fresh'), with_field=True)[0].state_dict()
    assert not all(torch.equal(a[k], c[k]) for k in a)
    with pytest.raises(ValueError, match='no checkpoint to resume from'):
        train(
            cfg, cache, str(tmp_path / 'none'), vox, device='cpu', progress=False, resume='required'
        )


def test_training_runs_with_keyframe_balanced_sampling(tmp_path):
    cfg, vox = _setup(tmp_path)
    d = cfg.to_dict()
    d['train']['sampling'] = 'keyframe_balanced'
    cfg = GNFactorConfig.from_dict(d)
    losses = train(
        cfg,
        str(tmp_path / 'cache'),
        str(tmp_path / 'run'),
        vox,
        iterations=2,
        device='cpu',
        progress=False,
    )
    assert all(np.isfinite(v) for v in losses.values())
    assert latest_checkpoint(tmp_path / 'run').name == 'step_0000002'
    assert (
        GNFactorConfig.from_yaml(tmp_path / 'run' / 'config.yaml').train.sampling
        == 'keyframe_balanced'
    )


def test_bad_sampling_is_refused_with_the_key():
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    assert d['train']['sampling'] == 'task_uniform'  # the official code's, in every bundled config
    d['train']['sampling'] = 'balanced'
    with pytest.raises(ValueError, match='train.sampling'):
        GNFactorConfig.from_dict(d)
    for sampling, weights, match in (
        ('uniform', {'push_buttons': 9}, 'need train.sampling task_uniform'),
        ('task_uniform', {'push_buttons': 0}, 'numbers > 0'),
        ('task_uniform', {'push_buttons': 'nine'}, 'numbers > 0'),
        ('task_uniform', ['push_buttons'], 'a mapping task: weight'),
    ):
        d['train'].update(sampling=sampling, task_weights=weights)
        with pytest.raises(ValueError, match=match):
            GNFactorConfig.from_dict(d)


def test_a_signal_stops_train_with_a_checkpoint_and_exit_code_3(tmp_path, capsys):
    import signal
    import threading
    import time

    cfg, _ = _setup(tmp_path, iterations=500)
    cfg.train.checkpoint_every = 1000  # only the stop saves one
    cfg_file = tmp_path / 'tiny.yaml'
    cfg.to_yaml(cfg_file)
    out = tmp_path / 'run'

    def kill_after_the_first_step() -> None:  # SIGTERM as a session's end sends it
        deadline = time.monotonic() + 60.0
        while not (out / 'losses.jsonl').is_file() and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=kill_after_the_first_step, daemon=True).start()
    args = ['--config', str(cfg_file), '--data', str(tmp_path / 'cache'), '--out', str(out)]
    assert train_main(args) == EXIT_STOPPED == 3
    step = int(latest_checkpoint(out).name.split('_')[1])
    assert 1 <= step < 500
    assert f'stopped at step {step} of 500' in capsys.readouterr().err
    # Finished (here: --stop-at the saved step), it exits 0.
    assert train_main([*args, '--stop-at', str(step)]) == 0


def test_init_fine_tunes_from_other_weights_and_the_card_says_so(tmp_path):
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train'].update(iterations=2, checkpoint_every=100, log_every=1, image_every=100)
    cfg = GNFactorConfig.from_dict(d)
    vox = perception_voxelizer(cfg)
    base_eps = [synthetic_episode(seed=s, instruction=f'lift block {s}') for s in (0, 1)]
    for s, ep in enumerate(base_eps):
        ep.info = {'task': 'lift', 'variation': s, 'seed': 40 + s, 'bag': f'/bags/lift{s}'}
    build_cache(base_eps, str(tmp_path / 'base_cache'), cfg, progress=False)
    train(cfg, str(tmp_path / 'base_cache'), str(tmp_path / 'base'), vox, device='cpu',
          progress=False)  # fmt: skip
    base = latest_checkpoint(tmp_path / 'base')
    new = synthetic_episode(seed=5, instruction='push block 5')
    new.info = {'task': 'push', 'variation': 0, 'seed': 7, 'bag': '/bags/push0'}
    build_cache([new], str(tmp_path / 'cache'), cfg, progress=False)
    # A vanishing lr: the fine-tuning steps leave the parameters where they started, so they
    # show which weights those were.
    d['train']['lr'] = 1e-12
    still = GNFactorConfig.from_dict(d)
    train(still, str(tmp_path / 'cache'), str(tmp_path / 'ft'), vox, device='cpu',
          progress=False, init_from=base)  # fmt: skip
    train(still, str(tmp_path / 'cache'), str(tmp_path / 'scratch'), vox, device='cpu',
          progress=False)  # fmt: skip

    def params(run):
        model = load_model(latest_checkpoint(tmp_path / run), with_field=True)[0]
        return dict(model.named_parameters())

    theirs, ours, scratch = params('base'), params('ft'), params('scratch')
    assert all(torch.allclose(theirs[k], ours[k], rtol=0, atol=1e-8) for k in theirs)
    assert not all(torch.allclose(theirs[k], scratch[k], rtol=0, atol=1e-3) for k in theirs)
    ck = latest_checkpoint(tmp_path / 'ft')
    card = read_card(ck)
    init = card.training['init_from']
    assert init['checkpoint'] == str(base) and init['steps'] == 2 and init['config'] == 'tiny'
    assert init['model_sha256'] == json.loads((base / 'manifest.json').read_text())['model_sha256']
    assert [t.task for t in card.tasks] == ['push']  # this run's data
    assert card.task_names() == ['push', 'lift']  # what the weights learned
    assert card.instructions() == ['lift block 0', 'lift block 1', 'push block 5']
    assert 'initialised from tiny at 2 steps' in (ck / 'README.md').read_text()
    assert 'scratch' not in json.dumps(read_card(latest_checkpoint(tmp_path / 'scratch')).training)
    assert 'init_from' not in read_card(latest_checkpoint(tmp_path / 'scratch')).training
    # A resumed run keeps its record; it refuses other initial weights.
    train(still, str(tmp_path / 'cache'), str(tmp_path / 'ft'), vox, iterations=3, device='cpu',
          progress=False, init_from=base)  # fmt: skip
    assert read_card(latest_checkpoint(tmp_path / 'ft')).training['init_from'] == init
    with pytest.raises(ValueError, match='did not start from these weights'):
        train(still, str(tmp_path / 'cache'), str(tmp_path / 'scratch'), vox, iterations=3,
              device='cpu', progress=False, init_from=base)  # fmt: skip
    # A run without the field fine-tunes the policy of a field-on checkpoint.
    d['field']['enabled'] = False
    train(GNFactorConfig.from_dict(d), str(tmp_path / 'cache'), str(tmp_path / 'nofield'), vox,
          device='cpu', progress=False, init_from=base)  # fmt: skip
    policy = dict(load_model(latest_checkpoint(tmp_path / 'nofield'))[0].named_parameters())
    assert policy and all(torch.allclose(theirs[k], policy[k], rtol=0, atol=1e-8) for k in policy)
    d['field']['enabled'] = True
    # Weights of another shape, or of another scene, are refused before any step.
    d['model']['latent_dim'] = 48
    with pytest.raises(ValueError, match=r'--init .*shape mismatches'):
        train(GNFactorConfig.from_dict(d), str(tmp_path / 'cache'), str(tmp_path / 'wide'), vox,
              device='cpu', progress=False, init_from=base)  # fmt: skip
    d['model']['latent_dim'] = 32
    d['model']['scene_bounds'] = [0.2, -0.5, 0.0, 1.2, 0.5, 1.2]
    tall = GNFactorConfig.from_dict(d)
    build_cache([new], str(tmp_path / 'tall_cache'), tall, progress=False)
    with pytest.raises(ValueError, match=r'--init .*scene bounds'):
        train(tall, str(tmp_path / 'tall_cache'), str(tmp_path / 'tall'),
              perception_voxelizer(tall), device='cpu', progress=False, init_from=base)  # fmt: skip
    assert not (tmp_path / 'wide' / 'checkpoints').exists()
    # An instruction route the base lacks is added at its identity initialisation: the
    # fine-tuning run starts from the base's outputs, and its card lists what was added.
    d['model']['scene_bounds'] = cfg.model.scene_bounds
    d['model']['lang_match'] = True
    train(GNFactorConfig.from_dict(d), str(tmp_path / 'cache'), str(tmp_path / 'match'), vox,
          device='cpu', progress=False, init_from=base)  # fmt: skip
    matched = latest_checkpoint(tmp_path / 'match')
    added = read_card(matched).training['init_from']['added']
    assert added and all(k.startswith(('policy.lang_match.', 'policy.lang_match_code.'))
                         for k in added)  # fmt: skip
    assert 'policy.lang_match.weight' in added
    start = GNFactorModel(GNFactorConfig.from_dict(d))  # the run's model before its first step
    encoder_name = (json.loads((base / 'manifest.json').read_text()).get('extra') or {}).get(
        'language_encoder_name', ''
    )
    start.load_state_dict(initial_weights(base, start, start.cfg, encoder_name)[0])
    with_route, without = start.policy.eval(), load_model(base)[0].policy.eval()
    n = cfg.model.grid_size
    voxels = torch.rand(1, 10, n, n, n) * 2 - 1
    proprio, lang = torch.rand(1, 4), torch.randn(1, cfg.model.lang_tokens, cfg.language.width)
    with torch.no_grad():
        a, b = with_route(voxels, proprio, lang), without(voxels, proprio, lang)
    assert torch.allclose(a['trans'], b['trans'], atol=1e-5)
    assert 'added' not in init  # the plain fine-tuning run above added nothing
    # train.train_only: the gate alone is fitted onto the base, every other weight stays.
    d['model'].update(lang_match=False, lang_gate=True)
    d['train'].update(lr=1e-2, train_only=['policy.lang_gate.', 'policy.lang_gate_code.'])
    train(GNFactorConfig.from_dict(d), str(tmp_path / 'cache'), str(tmp_path / 'gate'), vox,
          device='cpu', progress=False, init_from=base)  # fmt: skip
    gated = params('gate')
    assert all(torch.equal(theirs[k], gated[k]) for k in theirs)
    assert gated['policy.lang_gate.weight'].abs().sum() > 0  # zero-initialised, now trained


def test_the_train_command_refuses_an_init_that_is_not_a_checkpoint(tmp_path, capsys):
    cfg, _ = _setup(tmp_path)
    cfg_file = tmp_path / 'tiny.yaml'
    cfg.to_yaml(cfg_file)
    (tmp_path / 'not_a_checkpoint').mkdir()
    for init, what in ((tmp_path / 'missing', 'no such directory'),
                       (tmp_path / 'not_a_checkpoint', 'manifest.json missing')):  # fmt: skip
        rc = train_main(['--config', str(cfg_file), '--data', str(tmp_path / 'cache'),
                         '--out', str(tmp_path / 'run'), '--init', str(init)])  # fmt: skip
        assert rc == 2
        err = capsys.readouterr().err
        assert err.startswith('train: error: --init:') and what in err, err
    assert not (tmp_path / 'run').exists()  # refused before anything was written
