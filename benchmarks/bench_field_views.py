"""What observation-time field targets cost: collect, bag size, sample cache, per sample read.

Runs the installed `collect` twice on the same task, seeds and ring (`--nerf-views V`): the
baseline with ring views at the keyframes only (`--nerf-every 0`, the field's targets before
2026-12-21: data.field_views keyframe) and with observation sets (`--nerf-every N`, the default
10: data.field_views observation). For each it builds the sample cache with that choice
(one process) and reads every sample once (with SE(3) augmentation, as training does), and
prints JSON: collect wall time, bag MB and ring sets per episode, samples and target views per
sample, cache build s per episode, cache kB per sample, read ms per sample.

Run: . scripts/env.sh && python benchmarks/bench_field_views.py --episodes 8 --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

from gnfactor_bringup.process_graph import executable_path


def _dir_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file()) / 2**20


def _collect(args, every: int, out: Path) -> dict:
    cmd = [
        str(executable_path('gnfactor_bringup', 'collect')),
        '--task', args.task, '--episodes', str(args.episodes), '--workers', str(args.workers),
        '--nerf-views', str(args.nerf_views), '--nerf-every', str(every),
        '--domain-id', str(args.domain_id), '--out', str(out),
    ]  # fmt: skip
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if r.returncode != 0:
        raise RuntimeError(f'collect failed ({r.returncode}): {r.stderr[-2000:]}')
    from gnfactor_episodes.episode_bag import keyframe_view_count

    index = json.loads((out / 'index.json').read_text())
    kept = index['episodes']
    ring = sum(e['messages'].get('/sim/nerf_views/color', 0) for e in kept)
    keyframe_views = sum(keyframe_view_count(out / e['path']) for e in kept)
    return {
        'episodes_kept': len(kept),
        'collect_wall_s': round(wall, 1),
        'bag_mb_per_episode': round(sum(_dir_mb(out / e['path']) for e in kept) / len(kept), 2),
        'keyframe_sets_per_episode': round(keyframe_views / args.nerf_views / len(kept), 2),
        'observation_sets_per_episode': round(
            (ring - keyframe_views) / args.nerf_views / len(kept), 2
        ),
    }


def _cache(args, bags: Path, field_views: str, out: Path) -> dict:
    import numpy as np

    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.data import SampleCache
    from gnfactor_policy.episode_dataset import build_cache_from_bags
    from gnfactor_policy.train import perception_voxelizer

    d = GNFactorConfig.from_yaml(args.config).to_dict()
    d['data']['field_views'] = field_views
    cfg = GNFactorConfig.from_dict(d)
    t0 = time.perf_counter()
    manifest = build_cache_from_bags(bags, out, cfg, workers=0, progress=False)
    build = time.perf_counter() - t0
    ds = SampleCache(str(out), cfg, perception_voxelizer(cfg), augment=True)
    views = []
    t0 = time.perf_counter()
    for i in range(len(ds)):
        views.append(len(ds[i].target_rgb))
    read = time.perf_counter() - t0
    n = manifest['samples']
    return {
        'field_views': field_views,
        'samples_per_episode': round(n / len(manifest['shards']), 1),
        'target_views_per_sample': round(float(np.mean(views)), 2),
        'samples_with_ring_views_pct': round(100.0 * float(np.mean(np.array(views) > 1)), 1),
        'cache_build_s_per_episode': round(build / len(manifest['shards']), 3),
        'cache_kb_per_sample': round(_dir_mb(out) * 1024 / n, 1),
        'read_ms_per_sample': round(1000 * read / n, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--task', default='push_buttons')
    ap.add_argument('--episodes', type=int, default=8)
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--nerf-views', type=int, default=8)
    ap.add_argument('--nerf-every', type=int, default=10)
    ap.add_argument('--config', default='sim50')
    ap.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 46)))
    args = ap.parse_args()
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, every, views in (
            ('baseline_keyframe_views', 0, 'keyframe'),
            ('observation_views', args.nerf_every, 'observation'),
        ):
            bags = Path(tmp) / name
            runs[name] = _collect(args, every, bags)
            runs[name].update(_cache(args, bags, views, Path(tmp) / f'{name}_cache'))
    base = runs['baseline_keyframe_views']
    obs = runs['observation_views']
    lscpu = subprocess.run(['lscpu'], capture_output=True, text=True).stdout.splitlines()
    cpu = next((x.split(':', 1)[1].strip() for x in lscpu if x.startswith('Model name')), '')
    print(
        json.dumps(
            {
                'task': args.task,
                'episodes': args.episodes,
                'workers': args.workers,
                'nerf_views': args.nerf_views,
                'nerf_every': args.nerf_every,
                'config': args.config,
                'machine': f'{os.cpu_count()} cores, {cpu or platform.processor()}',
                'python': platform.python_version(),
                'runs': runs,
                'collect_wall_ratio': round(obs['collect_wall_s'] / base['collect_wall_s'], 2),
                'bag_size_ratio': round(obs['bag_mb_per_episode'] / base['bag_mb_per_episode'], 2),
                'cache_size_ratio': round(
                    obs['cache_kb_per_sample'] / base['cache_kb_per_sample'], 2
                ),
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
