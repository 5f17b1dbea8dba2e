import pytest

from gnfactor_policy.config import GNFactorConfig


@pytest.mark.parametrize('name', ['tiny', 'full'])
def test_bundled_configs_load_and_round_trip(name, tmp_path):
    cfg = GNFactorConfig.from_yaml(name)
    assert cfg.name == name
    cfg.to_yaml(tmp_path / 'c.yaml')
    again = GNFactorConfig.from_yaml(tmp_path / 'c.yaml')
    assert again == cfg


def test_full_matches_paper_sizes():
    m = GNFactorConfig.from_yaml('full').model
    assert (m.grid_size, m.num_latents, m.latent_dim, m.self_layers, m.rotation_bins) == (
        100,
        2048,
        512,
        6,
        72,
    )
    assert m.patch_grid == 20


def test_unknown_key_and_wrong_type_are_refused():
    d = GNFactorConfig().to_dict()
    d['model']['latents'] = 3
    with pytest.raises(ValueError, match='unknown keys.*latents'):
        GNFactorConfig.from_dict(d)
    d = GNFactorConfig().to_dict()
    d['model']['grid_size'] = '100'
    with pytest.raises(ValueError, match='model.grid_size'):
        GNFactorConfig.from_dict(d)


def test_inconsistent_settings_are_refused():
    d = GNFactorConfig().to_dict()
    d['model']['scene_bounds'] = [0, 0, 0, 1, -1, 1]
    with pytest.raises(ValueError, match='scene_bounds'):
        GNFactorConfig.from_dict(d)
    d = GNFactorConfig().to_dict()
    d['model']['grid_size'] = 99
    with pytest.raises(ValueError, match='patch_size'):
        GNFactorConfig.from_dict(d)
