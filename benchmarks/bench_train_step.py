"""Training-step time of a config: channels-last against contiguous volumes, on CPU or CUDA.

The channels-last policy volumes (the training default) run against the contiguous layout (the
naive baseline), in the same run. Prints JSON.

    python benchmarks/bench_train_step.py --config sim50 --threads 2
    python benchmarks/bench_train_step.py --config full --device cuda --precision bf16

A step = policy forward + field rendering of `field.rays_per_step` rays + losses + backward +
LAMB update, batch `train.batch_size`, on synthetic inputs (a random sparse occupancy grid; the
step time does not depend on the content), under bf16 autocast with `--precision bf16` as
`train` runs on a GPU. Data loading is not included (it runs ahead in DataLoader workers,
~7 ms per sim sample). `--fixed-batch` trains on one batch throughout and reports its first
and last losses: a short training run that must fit it (the GPU check's "short run").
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


def measure(
    cfg: GNFactorConfig,
    channels_last: bool,
    steps: int,
    warmup: int,
    device: str = 'cpu',
    bf16: bool = False,
    fixed_batch: bool = False,
) -> dict:
    """Median/p90 seconds per training step with the given policy memory format and device."""
    torch.manual_seed(0)
    dev = torch.device(device)
    model = GNFactorModel(cfg, lang_width=cfg.language.width).to(dev)
    fmt = torch.channels_last_3d if channels_last else torch.contiguous_format
    model.policy.to(memory_format=fmt)
    model.train()
    stepper = TrainStep(model)
    opt = Lamb(model.parameters(), lr=cfg.train.lr)
    gen = torch.Generator().manual_seed(0)

    def make_batch() -> tuple:
        batch, rays = synthetic_batch(cfg, cfg.train.batch_size, gen)
        batch = {k: v.to(dev) for k, v in batch.items()}
        batch['voxels'] = batch['voxels'].contiguous(memory_format=fmt)
        return batch, {k: v.to(dev) for k, v in rays.items()}

    def sync() -> None:
        if dev.type == 'cuda':
            torch.cuda.synchronize()

    fixed = make_batch() if fixed_batch else None
    times, losses_seen = [], []
    if dev.type == 'cuda':
        torch.cuda.reset_peak_memory_stats(dev)
    t_run = time.perf_counter()
    for i in range(warmup + steps):
        batch, rays = fixed or make_batch()
        sync()
        t0 = time.perf_counter()
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=bf16):
            losses = stepper(batch, rays if model.field is not None else None)
        opt.zero_grad(set_to_none=True)
        losses['total'].backward()
        opt.step()
        sync()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
        if fixed_batch:
            losses_seen.append(float(losses['total']))
    out = {
        'median_s': round(float(np.median(times)), 4),
        'p90_s': round(float(np.percentile(times, 90)), 4),
        'steps_per_s': round(1.0 / float(np.median(times)), 2),
        'steps': steps,
        'wall_s': round(time.perf_counter() - t_run, 1),
    }
    if dev.type == 'cuda':
        out['cuda_peak_mb'] = round(torch.cuda.max_memory_allocated(dev) / 2**20, 1)
    if fixed_batch:
        out['loss_first'] = round(losses_seen[0], 4)
        out['loss_last'] = round(losses_seen[-1], 4)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default='sim50')
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--steps', type=int, default=15)
    ap.add_argument('--warmup', type=int, default=3)
    ap.add_argument('--device', default='cpu', help='cpu, cuda or cuda:N')
    ap.add_argument('--precision', choices=('fp32', 'bf16'), default='fp32')
    ap.add_argument('--fixed-batch', action='store_true', help='train on one batch (losses)')
    ap.add_argument('--no-baseline', action='store_true', help='skip the contiguous baseline')
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = GNFactorConfig.from_yaml(args.config)
    run = dict(
        steps=args.steps,
        warmup=args.warmup,
        device=args.device,
        bf16=args.precision == 'bf16',
        fixed_batch=args.fixed_batch,
    )
    fast = measure(cfg, True, **run)
    naive = None if args.no_baseline else measure(cfg, False, **run)
    gpu = torch.cuda.get_device_name(torch.device(args.device)) if 'cuda' in args.device else ''
    print(
        json.dumps(
            {
                'config': cfg.name,
                'batch_size': cfg.train.batch_size,
                'rays_per_step': cfg.field.rays_per_step,
                'device': args.device,
                'gpu': gpu,
                'precision': args.precision,
                'threads': args.threads,
                'torch': torch.__version__,
                'cpu': platform.processor() or platform.machine(),
                'channels_last': fast,
                'contiguous_baseline': naive,
                'speedup': None
                if naive is None
                else round(naive['median_s'] / fast['median_s'], 2),
            },
            indent=1,
        )
    )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
