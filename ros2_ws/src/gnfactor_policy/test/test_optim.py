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
