"""LAMB optimiser as used by PerAct/GNFactor (cybertronai pytorch-lamb semantics).

No bias correction; the weight norm in the trust ratio is clamped to ``trust_clip`` (10); weight
decay is added to the Adam step before the trust ratio (decoupled, as in the LAMB paper).

A parameter group with ``adapt: False`` takes the plain (Adam-like) step, trust ratio 1. LAMB's
step is proportional to the weight's norm, so a zero-initialised weight takes one step of ~lr
per element and then steps of ~lr^2: it never grows (model.proprio_skip's FiLM stayed below
9e-4 over 5000 steps). Zero-initialised layers go in such a group (train.optimizer_groups).
"""

from __future__ import annotations

from typing import Iterable, Tuple

import torch
from torch.optim import Optimizer


class Lamb(Optimizer):
    """p -= lr * trust * (m / (sqrt(v) + eps) + wd * p), trust = min(|p|, clip) / |step|."""

    def __init__(
        self,
        params: Iterable,
        lr: float = 5e-4,
        betas: Tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-6,
        weight_decay: float = 0.0,
        trust_clip: float = 10.0,
    ):
        if lr <= 0.0:
            raise ValueError(f'Lamb: lr must be positive, got {lr}')
        if not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f'Lamb: betas must be in [0, 1), got {betas}')
        super().__init__(
            params,
            dict(
                lr=lr, betas=tuple(betas), eps=eps, weight_decay=weight_decay, trust_clip=trust_clip
            ),
        )

    @torch.no_grad()
    def step(self, closure=None):
        """One update of every parameter with a gradient."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            b1, b2 = group['betas']
            for p in group['params']:
                if p.grad is None:
                    continue
                g = p.grad.float()
                state = self.state[p]
                if not state:
                    state['step'] = torch.zeros((), dtype=torch.float32)
                    state['exp_avg'] = torch.zeros_like(p, dtype=torch.float32)
                    state['exp_avg_sq'] = torch.zeros_like(p, dtype=torch.float32)
                state['step'] += 1
                m, v = state['exp_avg'], state['exp_avg_sq']
                m.mul_(b1).add_(g, alpha=1.0 - b1)
                v.mul_(b2).addcmul_(g, g, value=1.0 - b2)
                update = m / (v.sqrt() + group['eps'])
                pf = p.float()
                if group['weight_decay']:
                    update.add_(pf, alpha=group['weight_decay'])
                w_norm = pf.norm().clamp(0.0, group['trust_clip'])
                u_norm = update.norm()
                trust = torch.where(
                    (w_norm > 0) & (u_norm > 0) & group.get('adapt', True),
                    w_norm / u_norm,
                    torch.ones_like(w_norm),
                )
                p.add_((update * (-group['lr'] * trust)).to(p.dtype))
        return loss
