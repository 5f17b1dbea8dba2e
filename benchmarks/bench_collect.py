"""Collection speed of `ros2 run gnfactor_bringup collect` (expert demonstrations, 128x128).

Runs the installed `collect` for one task several times and prints JSON: episodes per minute
(wall time of the whole command, graph start-up included, and of the episodes alone), sim
seconds per wall second, for
- the naive baseline: the same graph paced to the wall clock (`--realtime`, 1 worker);
- faster than real time (sim publishing /clock, the other nodes on sim time), 1 worker pinned
  to one core (taskset -c 0), 1 worker, and 2 workers (two graphs, two ROS domains).

Run: cd /work/main && . scripts/env.sh && python benchmarks/bench_collect.py --episodes 4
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


def run_collect(
    task: str, episodes: int, workers: int, domain: int, extra: list[str], pin: bool
) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'demos'
        cmd = [
            str(executable_path('gnfactor_bringup', 'collect')),
            '--task',
            task,
            '--episodes',
            str(episodes),
            '--workers',
            str(workers),
            '--out',
            str(out),
            '--domain-id',
            str(domain),
            *extra,
        ]
        if pin:
            cmd = ['taskset', '-c', '0', *cmd]
        t0 = time.monotonic()
        r = subprocess.run(
            cmd, capture_output=True, text=True, env={**os.environ, 'OMP_NUM_THREADS': '1'}
        )
        wall = time.monotonic() - t0
        if r.returncode != 0:
            raise RuntimeError(f'collect failed ({r.returncode}): {r.stderr[-2000:]}')
        index = json.loads((out / 'index.json').read_text())
    rows = index['episodes'] + index['failed']
    sim = sum(e['sim_seconds'] for e in rows)
    episode_wall = sum(e['wall_seconds'] for e in rows) / workers
    return {
        'workers': workers,
        'episodes': len(rows),
        'successes': len(index['episodes']),
        'wall_s': round(wall, 1),
        'episodes_per_min': round(60 * len(rows) / wall, 2),
        'episodes_per_min_excluding_startup': round(60 * len(rows) / episode_wall, 2),
        'sim_s_per_episode': round(sim / len(rows), 2),
        'sim_per_wall': round(sim / max(episode_wall, 1e-9) / workers, 2),
        'sim_per_wall_all_workers': round(sim / max(episode_wall, 1e-9), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--task', default='slide_block')
    ap.add_argument('--episodes', type=int, default=4)
    ap.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 46)))
    ap.add_argument('--nerf-views', type=int, default=0)
    args = ap.parse_args()
    extra = ['--nerf-views', str(args.nerf_views)]
    runs = {
        'baseline_realtime_1_worker': run_collect(
            args.task, args.episodes, 1, args.domain_id, extra + ['--realtime'], False
        ),
        'fast_1_worker_one_core': run_collect(
            args.task, args.episodes, 1, args.domain_id, extra, True
        ),
        'fast_1_worker': run_collect(args.task, args.episodes, 1, args.domain_id, extra, False),
        'fast_2_workers': run_collect(args.task, args.episodes, 2, args.domain_id, extra, False),
    }
    base = runs['baseline_realtime_1_worker']['episodes_per_min']
    for r in runs.values():
        r['speedup_vs_realtime'] = round(r['episodes_per_min'] / base, 2)
    cpu = next(
        (
            line.split(':', 1)[1].strip()
            for line in subprocess.run(
                ['lscpu'], capture_output=True, text=True
            ).stdout.splitlines()
            if line.startswith('Model name')
        ),
        platform.processor(),
    )
    print(
        json.dumps(
            {
                'task': args.task,
                'camera': '128x128 at 10 Hz',
                'nerf_views': args.nerf_views,
                'machine': f'{os.cpu_count()} cores, {cpu}',
                'python': platform.python_version(),
                'runs': runs,
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
