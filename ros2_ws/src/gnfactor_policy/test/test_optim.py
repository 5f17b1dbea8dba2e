import pytest
import torch

from gnfactor_policy.optim import Lamb


def test_one_step_matches_hand_computation():
    p = torch.nn.Parameter(torch.tensor([3.0, 4.0]))
    p.grad = torch.tensor([0.5, -1.0])
    Lamb([p], lr=0.1, betas=(0.9, 0.999), eps=1e-6, weight_decay=0.01).step()
    g = torch.tensor([0.5, -1.0])
    m, v = 0.1 * g, 0.001 * g * g  # no bias correction
    upd = m / (v.sqrt() + 1e-6) + 0.01 * torch.tensor([3.0, 4.0])
    trust = 5.0 / upd.norm()
    expect = torch.tensor([3.0, 4.0]) - 0.1 * trust * upd
    assert torch.allclose(p.detach(), expect, atol=1e-6)


def test_trust_ratio_weight_norm_is_clamped():
    p = torch.nn.Parameter(torch.tensor([30.0, 40.0]))  # norm 50 -> clamped to 10
    p.grad = torch.tensor([1.0, 1.0])
    Lamb([p], lr=0.1).step()
    upd = (0.1 * torch.ones(2)) / ((0.001 * torch.ones(2)).sqrt() + 1e-6)
    expect = torch.tensor([30.0, 40.0]) - 0.1 * (10.0 / upd.norm()) * upd
    assert torch.allclose(p.detach(), expect, atol=1e-5)


def test_zero_weights_use_trust_one():
    p = torch.nn.Parameter(torch.zeros(3))
    p.grad = torch.ones(3)
    Lamb([p], lr=0.5).step()
    assert torch.allclose(p.detach(), -0.5 * torch.ones(3) * (0.1 / (0.001**0.5 + 1e-6)), atol=1e-5)


def test_a_zero_initialised_weight_only_grows_without_the_trust_ratio():
    """LAMB's step scales with |w|: from zero, one ~lr step, then ~lr^2 steps (proprio_skip)."""
    grown = {}
    for adapt in (True, False):
        w = torch.nn.Parameter(torch.zeros(64))
        opt = Lamb([{'params': [w], 'adapt': adapt}], lr=3e-3)
        for _ in range(100):
            w.grad = torch.ones(64)  # a steady gradient: the weight should move steadily
            opt.step()
        grown[adapt] = float(w.abs().max())
    # With LAMB: the first step (trust 1, ~3 lr), then x(1 + lr) per step: 0.013 after 100.
    assert grown[True] < 0.02, grown
    assert grown[False] > 0.5, grown  # ~3 lr per step (no bias correction), 100 steps


def test_train_puts_the_zero_initialised_film_in_the_plain_step_group():
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel
    from gnfactor_policy.train import optimizer_groups

    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['model']['proprio_skip'] = True
    model = GNFactorModel(GNFactorConfig.from_dict(d))
    groups = optimizer_groups(model)
    film = {id(p) for p in model.policy.proprio_skip.parameters()}
    assert [g.get('adapt', True) for g in groups] == [True, False]
    assert {id(p) for p in groups[1]['params']} == film
    assert sum(len(g['params']) for g in groups) == len(list(model.parameters()))
    routes = ('lang_latents', 'lang_film', 'lang_match', 'lang_gate')
    d['model'].update({route: True for route in routes})  # the instruction's routes too
    model = GNFactorModel(GNFactorConfig.from_dict(d))
    plain = {id(p) for p in optimizer_groups(model)[1]['params']}
    zero_init = [model.policy.proprio_skip] + [getattr(model.policy, r) for r in routes]
    assert plain == {id(p) for layer in zero_init for p in layer.parameters()}


def test_train_only_freezes_every_other_parameter_and_refuses_an_unknown_prefix():
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel
    from gnfactor_policy.train import freeze_all_but, optimizer_groups

    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['model']['lang_gate'] = True
    model = GNFactorModel(GNFactorConfig.from_dict(d))
    everything = [n for n, _ in model.named_parameters()]
    assert freeze_all_but(model, []) == everything  # nothing named: everything trains
    assert all(p.requires_grad for p in model.parameters())
    kept = freeze_all_but(model, ['policy.lang_gate.', 'policy.lang_gate_code.'])
    assert kept == [n for n in everything if n.startswith('policy.lang_gate')] and len(kept) == 4
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable == set(kept)
    grouped = {id(p) for g in optimizer_groups(model) for p in g['params']}
    assert grouped == {id(p) for n, p in model.named_parameters() if n in trainable}
    with pytest.raises(ValueError, match=r"train.train_only: .*\['policy.lang_gates'\]"):
        freeze_all_but(model, ['policy.lang_gates'])
