import json

import pytest
import torch

from gnfactor_policy.checkpoint import (
    check_scene,
    load_model,
    load_optimizer_state,
    read_checkpoint,
    save_checkpoint,
)
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.model import GNFactorModel
from gnfactor_policy.optim import Lamb


@pytest.fixture
def saved(tmp_path):
    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    model = GNFactorModel(cfg)
    opt = Lamb(model.parameters())
    for p in model.parameters():
        p.grad = torch.ones_like(p) * 0.01
    opt.step()
    path = save_checkpoint(tmp_path / 'ck', model, cfg, step=7, optimizer=opt)
    return cfg, model, opt, path


def test_round_trip_gives_the_same_outputs(saved):
    cfg, model, _, path = saved
    assert sorted(p.name for p in path.iterdir()) == [
        'config.yaml',
        'manifest.json',
        'model.safetensors',
        'optimizer.safetensors',
        'trainer.json',
    ]
    loaded, cfg2, manifest = load_model(path, with_field=True)
    assert cfg2 == cfg and manifest['step'] == 7
    assert manifest['scene_bounds'] == cfg.model.scene_bounds and manifest['episode_length'] == 25
    model.eval()
    loaded.eval()
    x = torch.rand(1, 10, 20, 20, 20)
    p, lang = torch.rand(1, 4), torch.randn(1, 77, 32)
    with torch.no_grad():
        a, b = model(x, p, lang), loaded(x, p, lang)
    for k in a:
        assert torch.equal(a[k], b[k])
    inference, _, _ = load_model(path)  # the act node's path: no field built
    assert inference.field is None


def test_optimizer_state_round_trip(saved):
    cfg, model, opt, path = saved
    opt2 = Lamb(GNFactorModel(cfg).parameters())
    assert load_optimizer_state(path, opt2) == 7
    s1, s2 = opt.state_dict(), opt2.state_dict()
    for pid in s1['state']:
        assert torch.equal(s1['state'][pid]['exp_avg'], s2['state'][pid]['exp_avg'])


def test_corrupted_weights_are_refused(saved):
    *_, path = saved
    f = path / 'model.safetensors'
    data = bytearray(f.read_bytes())
    data[-10] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(ValueError, match='sha256'):
        read_checkpoint(path)


def test_mismatched_checkpoint_is_refused_with_names(saved, tmp_path):
    cfg, model, _, path = saved
    # A config whose sizes differ from the stored tensors.
    bad = tmp_path / 'bad'
    bad.mkdir()
    for name in ('model.safetensors', 'manifest.json'):
        (bad / name).write_bytes((path / name).read_bytes())
    d = cfg.to_dict()
    d['model']['latent_dim'] = 48
    GNFactorConfig.from_dict(d).to_yaml(bad / 'config.yaml')
    with pytest.raises(ValueError, match='shape mismatches.*perceiver'):
        load_model(bad)
    # Missing tensors (a model saved without its field, loaded as a training model that has one).
    no_field = save_checkpoint(tmp_path / 'nf', GNFactorModel(cfg, with_field=False), cfg)
    with pytest.raises(ValueError, match='missing tensors.*field'):
        load_model(no_field, with_field=True)
    # A manifest that does not list the file's tensors.
    m = json.loads((path / 'manifest.json').read_text())
    m['tensors'].pop(next(iter(m['tensors'])))
    (path / 'manifest.json').write_text(json.dumps(m))
    with pytest.raises(ValueError, match='differ from manifest'):
        read_checkpoint(path)
    with pytest.raises(ValueError, match='manifest.json missing'):
        read_checkpoint(tmp_path)


def test_scene_check():
    cfg = GNFactorConfig.from_yaml('tiny')
    check_scene(cfg, cfg.model.scene_bounds, 20)
    with pytest.raises(ValueError, match='grid size'):
        check_scene(cfg, cfg.model.scene_bounds, 100)
    with pytest.raises(ValueError, match='scene bounds'):
        check_scene(cfg, [0, 0, 0, 1, 1, 1], 20)
