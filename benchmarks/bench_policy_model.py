"""Benchmark the GNFactor policy: forward latency, peak memory (tiny, full), training step (tiny).

Each measurement runs in its own subprocess (clean peak RSS) with a fixed torch thread count.
The naive baseline is the same model with `fast_upsample: false` (upsample to 100^3, then the
k=5 conv: the original code's math), measured in the same run. CUDA figures are added when a GPU
is present. Prints one JSON object.

Usage: python benchmarks/bench_policy_model.py [--threads 1] [--skip-full] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def _measure(spec: dict) -> dict:
    import torch

    torch.set_num_threads(spec['threads'])
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel, policy_losses
    from gnfactor_policy.optim import Lamb

    cfg = GNFactorConfig.from_yaml(spec['config'])
    cfg.model.fast_upsample = spec['fast']
    dev = torch.device(spec['device'])
    torch.manual_seed(0)
    model = GNFactorModel(cfg, with_field=spec['mode'] == 'train').to(dev)
    n = cfg.model.grid_size
    b = spec.get('batch', 1)
    vox = torch.zeros(b, 10, n, n, n, device=dev)
    vox[:, :3].uniform_(-1, 1)
    vox[:, 9] = (torch.rand(b, n, n, n, device=dev) > 0.9).float()
    pro = torch.rand(b, 4, device=dev)
    lang = torch.randn(b, 77, cfg.language.width, device=dev)
    rss0 = _rss_mb()
    times, parts = [], {}
    bf16 = spec.get('bf16', False)

    def sync():
        if dev.type == 'cuda':
            torch.cuda.synchronize()

    if spec['mode'] == 'forward':
        model.eval()
        hooks = []
        if spec.get('breakdown'):
            for name in (
                'encoder',
                'perceiver',
                'up_in',
                'up_conv',
                'final',
                'trans_out',
                'spatial_softmax',
            ):
                mod = getattr(model.policy, name)
                hooks.append(
                    mod.register_forward_pre_hook(
                        lambda m, i, name=name: parts.__setitem__(name + '_t0', time.perf_counter())
                    )
                )
                hooks.append(
                    mod.register_forward_hook(
                        lambda m, i, o, name=name: parts.__setitem__(
                            name, parts.get(name, 0.0) + time.perf_counter() - parts[name + '_t0']
                        )
                    )
                )
        for _ in range(spec['repeats']):
            for k in [k for k in parts]:
                if not k.endswith('_t0'):
                    parts[k] = 0.0
            sync()
            t0 = time.perf_counter()
            with torch.no_grad(), torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                model(vox, pro, lang)
            sync()
            times.append(time.perf_counter() - t0)
    else:
        from gnfactor_policy.field import render_rays

        model.train()
        opt = Lamb(model.parameters(), lr=5e-4)
        tgt = dict(
            trans_index=torch.zeros(b, 3, dtype=torch.long, device=dev),
            rot_bins=torch.zeros(b, 3, dtype=torch.long, device=dev),
            gripper_open=torch.zeros(b, dtype=torch.long, device=dev),
            ignore_collisions=torch.zeros(b, dtype=torch.long, device=dev),
        )
        r = cfg.field.rays_per_step
        origins = torch.tensor([0.7, 0.0, 1.5], device=dev).expand(b, r, 3)
        dirs = torch.randn(b, r, 3, device=dev) * 0.2 + torch.tensor([0.0, 0.0, -1.0], device=dev)
        for _ in range(spec['repeats']):
            sync()
            t0 = time.perf_counter()
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                out = model(vox, pro, lang)
                loss = sum(policy_losses(out, **tgt).values())
                ren = render_rays(
                    lambda p, d: model.field(out['volume'], p, d), origins, dirs, cfg.field
                )
                loss = loss + 0.01 * sum(x.rgb.float().square().mean() for x in ren.values())
            opt.zero_grad()
            loss.backward()
            opt.step()
            sync()
            times.append(time.perf_counter() - t0)
    res = {
        'times_s': [round(t, 4) for t in times],
        'peak_rss_mb': round(_rss_mb(peak=True), 1),
        'rss_after_build_mb': round(rss0, 1),
    }
    if dev.type == 'cuda':
        res['cuda_peak_mb'] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
    if parts:
        res['breakdown_last_s'] = {
            k: round(v, 3) for k, v in parts.items() if not k.endswith('_t0')
        }
    return res


def _rss_mb(peak: bool = False) -> float:
    key = 'VmHWM:' if peak else 'VmRSS:'
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def run(spec: dict, timeout: int = 1800) -> dict:
    """Run one measurement in a fresh interpreter."""
    env = dict(
        os.environ, OMP_NUM_THREADS=str(spec['threads']), MKL_NUM_THREADS=str(spec['threads'])
    )
    p = subprocess.run(
        [sys.executable, __file__, '--child', json.dumps(spec)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )
    if p.returncode != 0:
        return {'error': p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def bench_cache(tmp: str) -> dict:
    """Sample cache: bytes per sample and reads per second (640 x 480 input, 80 x 60 targets)."""
    import shutil

    import numpy as np

    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.data import CameraView, Episode, Frame, SampleCache, build_cache

    cfg = GNFactorConfig.from_yaml('full')
    cfg.data.target_size = [80, 60]
    rng = np.random.default_rng(0)
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [0.7, 0.0, 1.2]
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    eps = []
    for e in range(2):
        frames = []
        for i in range(30):
            view = CameraView(
                rng.integers(0, 255, (480, 640, 3), dtype=np.uint8),
                rng.uniform(0.9, 1.1, (480, 640)).astype(np.float32),
                K,
                T,
            )
            moving = not (9 <= i <= 11 or 22 <= i <= 25)
            frames.append(
                Frame(
                    np.zeros(6),
                    np.full(6, 0.5) if moving else np.zeros(6),
                    0.0 if i < 15 else 0.85,
                    np.zeros(2),
                    np.array([0.6, 0.0, 0.3]),
                    np.array([1.0, 0, 0, 0]),
                    [view],
                )
            )
        eps.append(Episode('pick up the block', frames, f'e{e}'))
    out = os.path.join(tmp, 'bench_cache')
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    m = build_cache(eps, out, cfg, workers=0, progress=False)
    build_s = time.perf_counter() - t0
    size = sum(os.path.getsize(os.path.join(dp, f)) for dp, _, fs in os.walk(out) for f in fs)
    res = {
        'samples': m['samples'],
        'bytes_per_sample': int(size / m['samples']),
        'build_s_per_episode': round(build_s / len(eps), 3),
    }
    zero = np.zeros((10, 100, 100, 100), np.float32)
    ds = SampleCache(out, cfg, lambda views: zero)
    t0 = time.perf_counter()
    for i in range(len(ds)):
        ds[i]
    res['reads_per_s_without_voxelize'] = round(len(ds) / (time.perf_counter() - t0), 1)
    try:
        from gnfactor_policy.train import perception_voxelizer

        ds = SampleCache(out, cfg, perception_voxelizer(cfg), augment=True)
        t0 = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        res['reads_per_s_with_perception_voxelize_and_se3'] = round(
            len(ds) / (time.perf_counter() - t0), 1
        )
    except ImportError as exc:
        res['perception_voxelizer'] = f'unavailable: {exc}'
    shutil.rmtree(out, ignore_errors=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--skip-full', action='store_true')
    ap.add_argument('--full-threads', default='1,2', help='thread counts for the full forward')
    ap.add_argument('--out', default='')
    ap.add_argument('--child', default='')
    ap.add_argument('--cache-only', action='store_true', help='only the sample-cache figures')
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_measure(json.loads(args.child))))
        return 0
    import torch

    cpu = 'unknown'
    try:
        for line in subprocess.run(['lscpu'], capture_output=True, text=True).stdout.splitlines():
            if line.startswith('Model name'):
                cpu = line.split(':', 1)[1].strip()
    except OSError:
        pass
    out = {
        'machine': {
            'cpu': cpu,
            'python': platform.python_version(),
            'torch': torch.__version__,
            'cores': os.cpu_count(),
        }
    }
    torch.set_num_threads(args.threads)
    out['sample_cache'] = bench_cache(os.environ.get('TMPDIR', '/tmp'))
    if args.cache_only:
        print(json.dumps(out, indent=1))
        return 0
    t = args.threads
    out['tiny_forward_cpu'] = run(
        dict(config='tiny', fast=True, device='cpu', mode='forward', threads=t, repeats=20)
    )
    out['tiny_train_step_cpu'] = run(
        dict(config='tiny', fast=True, device='cpu', mode='train', threads=t, repeats=10, batch=2)
    )
    if not args.skip_full:
        for th in [int(x) for x in args.full_threads.split(',')]:
            out[f'full_forward_cpu_{th}t'] = run(
                dict(
                    config='full',
                    fast=True,
                    device='cpu',
                    mode='forward',
                    threads=th,
                    repeats=2,
                    breakdown=True,
                )
            )
            out[f'full_forward_cpu_{th}t_naive'] = run(
                dict(
                    config='full',
                    fast=False,
                    device='cpu',
                    mode='forward',
                    threads=th,
                    repeats=1,
                    breakdown=True,
                )
            )
    if torch.cuda.is_available():
        out['gpu'] = torch.cuda.get_device_name(0)
        for bf16 in (False, True):
            tag = 'bf16' if bf16 else 'fp32'
            out[f'full_forward_cuda_{tag}'] = run(
                dict(
                    config='full',
                    fast=True,
                    device='cuda',
                    mode='forward',
                    threads=t,
                    repeats=20,
                    bf16=bf16,
                    breakdown=False,
                )
            )
            out[f'full_forward_cuda_{tag}_naive'] = run(
                dict(
                    config='full',
                    fast=False,
                    device='cuda',
                    mode='forward',
                    threads=t,
                    repeats=20,
                    bf16=bf16,
                )
            )
        out['full_train_step_cuda_bf16'] = run(
            dict(
                config='full',
                fast=True,
                device='cuda',
                mode='train',
                threads=t,
                repeats=5,
                bf16=True,
                batch=2,
            )
        )
        out['tiny_train_step_cuda'] = run(
            dict(
                config='tiny',
                fast=True,
                device='cuda',
                mode='train',
                threads=t,
                repeats=10,
                batch=2,
            )
        )
    else:
        out['gpu'] = None
    text = json.dumps(out, indent=1)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)
    print(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
