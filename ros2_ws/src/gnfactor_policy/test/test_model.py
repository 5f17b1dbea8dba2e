import numpy as np
import pytest
import torch

from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.field import render_rays
from gnfactor_policy.inspect_model import inspect, instruction_sensitivity
from gnfactor_policy.model import (
    ConcatConv3d,
    GNFactorModel,
    decode_outputs,
    policy_losses,
    sentence_vector,
)
from gnfactor_policy.optim import Lamb
from gnfactor_policy.upsample import UpsampleConv3d


def test_full_parameter_counts_match_the_paper():
    r = inspect(GNFactorConfig.from_yaml('full'), 'meta')
    p = r['parameters']
    assert p['policy.encoder'] == 294192  # the original's MultiLayer3DEncoderShallow
    assert abs(r['policy_parameters'] - 41.8e6) / 41.8e6 < 0.01
    assert r['field_parameters'] == 170 * 512 + 512 + 5 * 2 * (512 * 512 + 512) + 512 * 516 + 516
    mo = r['module_outputs']
    assert mo['policy.encoder'] == [1, 128, 100, 100, 100]
    assert mo['policy.patchify'] == [1, 128, 20, 20, 20]
    assert mo['policy.perceiver'] == [1, 77 + 8000, 256]
    assert mo['policy.up_conv'] == [1, 128, 100, 100, 100]
    assert mo['policy.mlp'] == [1, 3 * 72 + 4]
    assert r['outputs']['trans'] == [1, 100, 100, 100]
    assert mo['field.render.coarse']['samples_per_ray'] == 64
    assert mo['field.render.fine']['samples_per_ray'] == 128
    assert mo['field.render.fine']['feat'] == [1, 8, 512]


def test_tiny_forward_shapes_on_cpu():
    cfg = GNFactorConfig.from_yaml('tiny')
    r = inspect(cfg, 'cpu')
    assert r['outputs'] == {
        'trans': [1, 20, 20, 20],
        'rot': [1, 3, 72],
        'grip': [1, 2],
        'coll': [1, 2],
        'volume': [1, 16, 20, 20, 20],
    }
    assert r['module_outputs']['policy.perceiver'] == [1, 77 + 64, 32]
    assert r['forward_s'] < 5.0


def test_instruction_sensitivity_tells_a_model_that_ignores_the_words():
    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    width = cfg.language.width
    model = GNFactorModel(cfg, lang_width=width, with_field=False).policy
    g = cfg.model.grid_size
    voxels, proprio = torch.rand(1, 10, g, g, g) * 2 - 1, torch.tensor([[1.0, 0.0, 0.0, 1.0]])
    langs = [torch.randn(1, cfg.model.lang_tokens, width) for _ in range(3)]
    read = instruction_sensitivity(model, voxels, proprio, langs)
    assert read.logit_change > 1e-3 and 0.0 < read.target_shift <= 1.0
    assert instruction_sensitivity(model, voxels, proprio, langs[:1] * 3) == (0.0, 0.0)
    model.train()
    with torch.no_grad():  # the words cut off: every instruction is the projection's bias
        model.lang_proj.weight.zero_()
    assert instruction_sensitivity(model, voxels, proprio, langs) == (0.0, 0.0)
    assert model.training  # left as it was


def test_the_target_shift_is_the_probability_an_instruction_moves():
    from gnfactor_policy.inspect_model import InstructionSensitivity

    class Fixed(torch.nn.Module):  # the translation logits are the instruction's first value
        def forward(self, voxels, proprio, lang):
            return {'trans': lang[:, :1, :4].reshape(1, 4)}

    same, shifted, moved = torch.zeros(1, 1, 4), torch.full((1, 1, 4), 7.0), torch.zeros(1, 1, 4)
    moved[0, 0, 3] = 50.0  # all the probability on the last cell, from 1/4 uniform
    r = instruction_sensitivity(Fixed(), None, None, [same, shifted, moved])
    assert isinstance(r, InstructionSensitivity)
    assert r.logit_change == 50.0
    assert abs(r.target_shift - 0.75) < 1e-6
    r = instruction_sensitivity(Fixed(), None, None, [same, shifted])
    assert r.logit_change == 7.0 and r.target_shift < 1e-6  # a shift of every logit moves nothing


# The instruction's routes beside the word tokens.
SENTENCE_ROUTES = ('lang_latents', 'lang_film', 'lang_match', 'lang_gate')


def _with_route(route: str, on: bool) -> GNFactorConfig:
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['model'][route] = on
    return GNFactorConfig.from_dict(d)


def test_sentence_vector_is_the_mean_of_the_non_padding_tokens():
    lang = torch.zeros(2, 5, 3)
    lang[0, :2] = torch.tensor([[1.0, 2.0, 3.0], [3.0, 0.0, -1.0]])
    lang[1] = 1.0
    v = sentence_vector(lang)
    assert torch.allclose(v[0], torch.tensor([2.0, 1.0, 1.0]))
    assert torch.allclose(v[1], torch.ones(3))
    assert torch.equal(sentence_vector(torch.zeros(1, 5, 3)), torch.zeros(1, 3))  # no 0/0


@pytest.mark.parametrize('route', SENTENCE_ROUTES)
def test_a_sentence_route_is_optional_off_by_default_and_starts_as_the_paper_model(route):
    for name in ('full', 'tiny', 'sim50'):
        assert getattr(GNFactorConfig.from_yaml(name).model, route) is False
    off = {n for n, _ in GNFactorModel(_with_route(route, False)).named_parameters()}
    assert not any(route in n for n in off)  # older checkpoints load unchanged
    torch.manual_seed(0)
    model = GNFactorModel(_with_route(route, True), with_field=False).policy.eval()
    layer = getattr(model, route)
    assert layer.weight.abs().sum() == 0  # zero-initialised: the paper's model
    cfg = model.cfg
    g, width = cfg.grid_size, model.lang_proj.in_features
    voxels, proprio = torch.rand(1, 10, g, g, g) * 2 - 1, torch.tensor([[1.0, 0.0, 0.0, 1.0]])
    langs = [torch.randn(1, cfg.lang_tokens, width) for _ in range(3)]
    with torch.no_grad():
        model.lang_proj.weight.zero_()  # the word tokens' route cut off
    assert instruction_sensitivity(model, voxels, proprio, langs) == (0.0, 0.0)
    with torch.no_grad():
        layer.weight.normal_(0.0, 0.1)
    assert instruction_sensitivity(model, voxels, proprio, langs).logit_change > 1e-3
    with torch.no_grad():  # the field's volume is the scene's, whatever the instruction
        volumes = [model(voxels, proprio, lang, scene_volume=True)['volume'] for lang in langs]
    assert all(torch.equal(v, volumes[0]) for v in volumes)


@pytest.mark.parametrize('route', SENTENCE_ROUTES)
def test_a_sentence_route_learns_an_instruction_the_word_tokens_cannot_carry(route):
    """One scene, two instructions, two target cells; the word tokens' projection frozen at 0.

    Without the route the model cannot tell the instructions apart (each cell's best
    probability is 1/2); with it, both targets are fitted.
    """
    from gnfactor_policy.train import optimizer_groups

    fitted = {}
    for on in (False, True):
        torch.manual_seed(0)
        model = GNFactorModel(_with_route(route, on), with_field=False)
        pol = model.policy
        cfg = pol.cfg
        g, width = cfg.grid_size, pol.lang_proj.in_features
        with torch.no_grad():
            pol.lang_proj.weight.zero_()
        pol.lang_proj.weight.requires_grad_(False)
        voxels = (torch.rand(1, 10, g, g, g) * 2 - 1).expand(2, -1, -1, -1, -1)
        proprio = torch.tensor([[1.0, 0.0, 0.0, 1.0]]).expand(2, -1)
        lang = torch.zeros(2, cfg.lang_tokens, width)
        lang[:, :3] = torch.randn(2, 3, width)
        target = torch.tensor([[2, 3, 4], [g - 3, g - 4, 5]])
        flat = (target[:, 0] * g + target[:, 1]) * g + target[:, 2]
        groups = [
            {**grp, 'params': [p for p in grp['params'] if p.requires_grad]}
            for grp in optimizer_groups(model)
        ]
        opt = Lamb(groups, lr=3e-3)
        pol.train()
        for _ in range(150):
            loss = torch.nn.functional.cross_entropy(
                pol(voxels, proprio, lang)['trans'].flatten(1), flat
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
        pol.eval()
        with torch.no_grad():
            prob = pol(voxels, proprio, lang)['trans'].flatten(1).softmax(1)
        fitted[on] = prob[torch.arange(2), flat].min().item()
    assert fitted[False] < 0.55, fitted
    assert fitted[True] > 0.8, fitted


def test_lang_gate_scales_the_voxel_features_but_not_the_index_channels():
    torch.manual_seed(0)
    model = GNFactorModel(_with_route('lang_gate', True), with_field=False).policy.eval()
    cfg = model.cfg
    g, width = cfg.grid_size, model.lang_proj.in_features
    voxels = torch.rand(1, 10, g, g, g) * 2 - 1
    proprio, lang = torch.tensor([[1.0, 0.0, 0.0, 1.0]]), torch.randn(1, cfg.lang_tokens, width)
    seen = []
    hook = model.encoder.register_forward_pre_hook(lambda _m, args: seen.append(args[0]))
    with torch.no_grad():
        model(voxels, proprio, lang)
        assert torch.equal(seen[-1], voxels)  # zero-initialised: every gate is 1
        model.lang_gate.weight.normal_(0.0, 0.5)
        out = model(voxels, proprio, lang, scene_volume=True)
        gated, scene = seen[-2], seen[-1]  # the policy's input, then the field's
    hook.remove()
    assert torch.equal(gated[:, 6:9], voxels[:, 6:9])  # (i, j, k) / grid_size untouched
    factor = gated[:, [0, 1, 2, 3, 4, 5, 9]] / voxels[:, [0, 1, 2, 3, 4, 5, 9]]
    assert factor.min() >= 0.0 and factor.max() <= 2.0 and factor.std() > 1e-3
    assert torch.allclose(factor, factor[:, :1].expand_as(factor), atol=1e-4)  # one per voxel
    assert torch.equal(scene, voxels) and 'volume' in out
    assert 'volume' not in model(voxels, proprio, lang)  # without scene_volume: one pass


def test_fast_upsample_equals_direct_computation():
    torch.manual_seed(0)
    for n, s, k in [(4, 5, 5), (3, 2, 3), (2, 3, 7)]:
        m = UpsampleConv3d(3, 4, k, s).double()
        x = torch.randn(2, 3, n, n + 1, n + 2, dtype=torch.float64, requires_grad=True)
        y_fast, y_ref = m(x), m.forward_reference(x)
        assert y_fast.shape == (2, 4, n * s, (n + 1) * s, (n + 2) * s)
        assert torch.allclose(y_fast, y_ref, atol=1e-12)
        g1 = torch.autograd.grad(y_fast.square().sum(), [x, m.weight, m.bias])
        g2 = torch.autograd.grad(y_ref.square().sum(), [x, m.weight, m.bias])
        for a, b in zip(g1, g2):
            assert torch.allclose(a, b, atol=1e-9)
    with torch.no_grad():  # the cached inference kernel follows weight updates
        m = UpsampleConv3d(2, 2, 5, 5)
        x = torch.randn(1, 2, 3, 3, 3)
        m(x)
        m.weight.mul_(2.0)
        assert torch.allclose(m(x), m.forward_reference(x), atol=1e-5)


def test_concat_conv_equals_conv_of_concatenation():
    m = ConcatConv3d(3, 2, 4, 3)
    a, b = torch.randn(1, 3, 5, 5, 5), torch.randn(1, 2, 5, 5, 5)
    assert torch.allclose(m(a, b), m.conv(torch.cat([a, b], 1)), atol=1e-5)


def _batch(cfg, seed=0, b=2):
    g = torch.Generator().manual_seed(seed)
    n = cfg.model.grid_size
    vox = torch.zeros(b, 10, n, n, n)
    vox[:, :3] = torch.rand(b, 3, n, n, n, generator=g) * 2 - 1
    vox[:, 9] = (torch.rand(b, n, n, n, generator=g) > 0.7).float()
    return vox, torch.rand(b, 4, generator=g), torch.randn(b, 77, cfg.language.width, generator=g)


def test_gradients_reach_every_trainable_module():
    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    model = GNFactorModel(cfg)
    vox, pro, lang = _batch(cfg)
    out = model(vox, pro, lang)
    tgt = dict(
        trans_index=torch.tensor([[1, 2, 3], [4, 5, 6]]),
        rot_bins=torch.tensor([[0, 36, 71], [5, 6, 7]]),
        gripper_open=torch.tensor([0, 1]),
        ignore_collisions=torch.tensor([1, 0]),
    )
    loss = sum(policy_losses(out, **tgt).values())
    origins = torch.tensor([[[0.7, 0.0, 1.2]]]).expand(2, 16, 3)
    dirs = torch.randn(2, 16, 3) * 0.2 + torch.tensor([0.0, 0.0, -1.0])
    ren = render_rays(lambda p, d: model.field(out['volume'], p, d), origins, dirs, cfg.field)
    loss = loss + sum(r.rgb.sum() + r.feat.square().sum() for r in ren.values())
    loss.backward()
    dead = [
        n
        for n, p in model.named_parameters()
        if p.requires_grad and (p.grad is None or p.grad.abs().sum() == 0)
    ]
    assert dead == []


def test_bf16_autocast_forward_on_cpu():
    cfg = GNFactorConfig.from_yaml('tiny')
    model = GNFactorModel(cfg, with_field=False).eval()
    vox, pro, lang = _batch(cfg, b=1)
    with torch.no_grad(), torch.autocast('cpu', dtype=torch.bfloat16):
        out = model(vox, pro, lang)
    assert all(torch.isfinite(v.float()).all() for v in out.values())


def test_tiny_overfits_one_keyframe():
    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    model = GNFactorModel(cfg, with_field=False)
    vox, pro, lang = _batch(cfg, b=1)
    tgt = dict(
        trans_index=torch.tensor([[13, 4, 7]]),
        rot_bins=torch.tensor([[0, 40, 17]]),
        gripper_open=torch.tensor([0]),
        ignore_collisions=torch.tensor([1]),
    )
    opt = Lamb(model.parameters(), lr=5e-3)
    solved_at = None
    for step in range(1, 301):
        out = model(vox, pro, lang)
        loss = sum(policy_losses(out, **tgt).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 10 == 0:
            model.eval()
            with torch.no_grad():
                d = decode_outputs(model(vox, pro, lang))[0]
            model.train()
            if (
                np.array_equal(d.trans_index, [13, 4, 7])
                and np.array_equal(d.rot_bins, [0, 40, 17])
                and d.gripper_open == 0
                and d.ignore_collisions == 1
            ):
                solved_at = step
                break
    assert solved_at is not None, f'not overfitted in 300 steps (last loss {float(loss):.3f})'


def _with_proprio_skip(on: bool) -> GNFactorConfig:
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['model']['proprio_skip'] = on
    return GNFactorConfig.from_dict(d)


def test_proprio_skip_is_optional_and_off_by_default():
    assert GNFactorConfig.from_yaml('full').model.proprio_skip is False
    names = {
        n for n, _ in GNFactorModel(_with_proprio_skip(False), with_field=False).named_parameters()
    }
    assert not any(
        'proprio_skip' in n for n in names
    )  # paper layout: older checkpoints load unchanged
    names = {
        n for n, _ in GNFactorModel(_with_proprio_skip(True), with_field=False).named_parameters()
    }
    assert {'policy.proprio_skip.weight', 'policy.proprio_skip.bias'} <= names


def test_proprio_film_off_keeps_only_the_concatenation():
    d = _with_proprio_skip(True).to_dict()
    d['model']['proprio_film'] = False
    cfg = GNFactorConfig.from_dict(d)
    torch.manual_seed(0)
    model = GNFactorModel(cfg, with_field=False)
    assert not any('proprio_skip' in n for n, _ in model.named_parameters())
    # The proprio still reaches the heads: the MLP takes the pooled features and its encoding.
    assert (
        model.policy.mlp[0].in_features
        == GNFactorModel(_with_proprio_skip(True), with_field=False).policy.mlp[0].in_features
    )
    vox, _, lang = _batch(cfg, b=1)
    vox, lang = vox.expand(2, -1, -1, -1, -1), lang.expand(2, -1, -1)
    pro = torch.tensor([[1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 11 / 12]])
    with torch.no_grad():
        out = model.policy(vox, pro, lang)
    assert not torch.allclose(out['rot'][0], out['rot'][1])


def test_proprio_skip_lets_the_time_feature_pick_the_keyframe():
    """One observation, two keyframe indices (time feature only) -> two different targets."""
    cfg = _with_proprio_skip(True)
    torch.manual_seed(0)
    model = GNFactorModel(cfg, with_field=False)
    vox, _, lang = _batch(cfg, b=1)
    vox, lang = vox.expand(2, -1, -1, -1, -1), lang.expand(2, -1, -1)
    pro = torch.tensor(
        [[1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 11 / 12]]
    )  # keyframes 0 and 1 of L = 25
    tgt = dict(
        trans_index=torch.tensor([[3, 4, 5], [15, 12, 9]]),
        rot_bins=torch.tensor([[0, 0, 0], [9, 9, 9]]),
        gripper_open=torch.tensor([1, 0]),
        ignore_collisions=torch.tensor([0, 0]),
    )
    opt = Lamb(model.parameters(), lr=5e-3)
    for step in range(300):
        loss = sum(policy_losses(model(vox, pro, lang), **tgt).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        d = decode_outputs(model(vox, pro, lang))
    assert [x.trans_index.tolist() for x in d] == [[3, 4, 5], [15, 12, 9]]
    assert [x.gripper_open for x in d] == [1, 0]
