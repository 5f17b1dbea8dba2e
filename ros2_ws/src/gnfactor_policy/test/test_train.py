import os
import socket

import numpy as np
import torch
import torch.multiprocessing as tmp_mp

from gnfactor_policy.checkpoint import load_model
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.data import build_cache
from gnfactor_policy.train import latest_checkpoint, perception_voxelizer, train

from synthetic import synthetic_episode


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
    from gnfactor_policy.train import EndlessWeightedSampler, keyframe_balanced_weights

    kf = [0] * 2 + [1] * 10 + [2] * 28  # the first keyframe is rare, as in collected demonstrations
    w = keyframe_balanced_weights(kf)
    assert np.allclose([w[np.asarray(kf) == k].sum() for k in (0, 1, 2)], 1.0)
    it = iter(EndlessWeightedSampler(w, torch.Generator().manual_seed(0), chunk=100))
    drawn = np.asarray([kf[next(it)] for _ in range(6000)])  # crosses many chunks
    shares = np.bincount(drawn, minlength=3) / len(drawn)
    assert np.all(np.abs(shares - 1 / 3) < 0.03), shares
    uniform = np.bincount(np.asarray(kf)[torch.randint(0, 40, (6000,)).numpy()], minlength=3) / 6000
    assert uniform[0] < 0.1  # what uniform sampling gives the first keyframe (2 of 40 samples)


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
    import pytest

    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['train']['sampling'] = 'balanced'
    with pytest.raises(ValueError, match='train.sampling'):
        GNFactorConfig.from_dict(d)
