"""Training-step time of a config on the CPU: channels-last against contiguous volumes.

The channels-last policy volumes (the training default) run against the contiguous layout (the
naive baseline), in the same run. Prints JSON.

    python benchmarks/bench_train_step.py --config sim50 --threads 2

A step = policy forward + field rendering of `field.rays_per_step` rays + losses + backward +
LAMB update, batch `train.batch_size`, on synthetic inputs (a random sparse occupancy grid; the
step time does not depend on the content). Data loading is not included (it runs ahead in
DataLoader workers, ~7 ms per sim sample).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import torch

from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.model import GNFactorModel
from gnfactor_policy.optim import Lamb
from gnfactor_policy.train import TrainStep


def synthetic_batch(cfg: GNFactorConfig, batch: int, gen: torch.Generator) -> tuple:
    """Make the inputs of one step: voxels with ~3 % occupied cells, targets, RGB/depth rays."""
    m, n = cfg.model, cfg.model.grid_size
    occ = (torch.rand(batch, 1, n, n, n, generator=gen) < 0.03).float()
    vox = torch.cat([torch.rand(batch, m.in_channels - 1, n, n, n, generator=gen) * occ, occ], 1)
    b = {
        'voxels': vox,
        'proprio': torch.rand(batch, m.proprio_dim, generator=gen),
        'lang': torch.randn(batch, m.lang_tokens, cfg.language.width, generator=gen),
        'trans_index': torch.randint(0, n, (batch, 3), generator=gen),
        'rot_bins': torch.randint(0, m.rotation_bins, (batch, 3), generator=gen),
        'gripper_open': torch.randint(0, 2, (batch,), generator=gen),
        'ignore_collisions': torch.randint(0, 2, (batch,), generator=gen),
    }
    r = cfg.field.rays_per_step
    lo, hi = torch.tensor(m.scene_bounds[:3]), torch.tensor(m.scene_bounds[3:])
    centre = (lo + hi) / 2
    origins = (
        centre + torch.tensor([-0.8, 0.0, 0.4]) + 0.01 * torch.randn(batch, r, 3, generator=gen)
    )
    dirs = torch.nn.functional.normalize(
        centre - origins + 0.1 * torch.randn(batch, r, 3, generator=gen), dim=-1
    )
    rays = {
        'origins': origins,
        'dirs': dirs,
        'rgb': torch.rand(batch, r, 3, generator=gen),
        'depth': torch.full((batch, r), 0.9),
    }
    return b, rays


def measure(cfg: GNFactorConfig, channels_last: bool, steps: int, warmup: int) -> dict:
    """Median/p90 seconds per training step with the given policy memory format."""
    torch.manual_seed(0)
    model = GNFactorModel(cfg, lang_width=cfg.language.width)
    fmt = torch.channels_last_3d if channels_last else torch.contiguous_format
    model.policy.to(memory_format=fmt)
    model.train()
    stepper = TrainStep(model)
    opt = Lamb(model.parameters(), lr=cfg.train.lr)
    gen = torch.Generator().manual_seed(0)
    times = []
    for i in range(warmup + steps):
        batch, rays = synthetic_batch(cfg, cfg.train.batch_size, gen)
        batch['voxels'] = batch['voxels'].contiguous(memory_format=fmt)
        t0 = time.perf_counter()
        losses = stepper(batch, rays if model.field is not None else None)
        opt.zero_grad(set_to_none=True)
        losses['total'].backward()
        opt.step()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    return {
        'median_s': round(float(np.median(times)), 4),
        'p90_s': round(float(np.percentile(times, 90)), 4),
        'steps': steps,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default='sim50')
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--steps', type=int, default=15)
    ap.add_argument('--warmup', type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = GNFactorConfig.from_yaml(args.config)
    naive = measure(cfg, False, args.steps, args.warmup)
    fast = measure(cfg, True, args.steps, args.warmup)
    print(
        json.dumps(
            {
                'config': cfg.name,
                'batch_size': cfg.train.batch_size,
                'rays_per_step': cfg.field.rays_per_step,
                'threads': args.threads,
                'torch': torch.__version__,
                'cpu': platform.processor() or platform.machine(),
                'channels_last': fast,
                'contiguous_baseline': naive,
                'speedup': round(naive['median_s'] / fast['median_s'], 2),
            },
            indent=1,
        )
    )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
