"""What a restarted `train` pays to check that its sample cache is complete.

Builds the sample cache of recorded episodes (`--data`, collect output directories) in a
temporary directory, then checks it again twice, as a restarted `train` does
(`episode_dataset.prepare_training_data`):

- baseline: every shard's DONE record without the bag fingerprint (a cache from before
  2026-12-25), so each episode is decoded to compute its shard key (the old check);
- fingerprint: the same cache with the fingerprints that the baseline check wrote back, so
  each shard is found from the bag's metadata.yaml and file sizes alone.

Prints JSON: episodes, build s, each check's s and s per episode, and the speed-up.

Run: . scripts/env.sh && python benchmarks/bench_cache_check.py \
  --data runs/table7_multitask_stage2/open_drawer/demos --config sim50 --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.episode_dataset import bag_paths, prepare_training_data


def _timed_check(data: list[str], run: Path, cfg: GNFactorConfig, workers: int) -> float:
    t0 = time.monotonic()
    prepare_training_data(data, run, cfg, workers=workers)
    return time.monotonic() - t0


def _strip_fingerprints(cache: Path) -> int:
    """Remove the bag fingerprint from every shard's DONE record; return how many had one."""
    stripped = 0
    for done_file in cache.glob('ep_*/DONE'):
        done = json.loads(done_file.read_text())
        stripped += done.pop('source', None) is not None
        done_file.write_text(json.dumps(done))
    return stripped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--data', nargs='+', required=True, help='collect output directories')
    ap.add_argument('--config', default='sim50', help='model config name or YAML path')
    ap.add_argument('--workers', type=int, default=2, help='cache-building processes')
    args = ap.parse_args()
    cfg = GNFactorConfig.from_yaml(args.config)
    episodes = len(bag_paths(args.data))
    with tempfile.TemporaryDirectory(prefix='bench_cache_check_') as tmp:
        run = Path(tmp)
        build = _timed_check(args.data, run, cfg, args.workers)
        stripped = _strip_fingerprints(run / 'sample_cache')
        baseline = _timed_check(args.data, run, cfg, args.workers)
        fingerprint = _timed_check(args.data, run, cfg, args.workers)
    print(
        json.dumps(
            {
                'machine': f'{platform.processor() or platform.machine()}, '
                f'{os.cpu_count()} cores, Python {platform.python_version()}',
                'config': args.config,
                'workers': args.workers,
                'episodes': episodes,
                'fingerprints_stripped': stripped,
                'build_s': round(build, 2),
                'check_by_decoding_s': round(baseline, 2),
                'check_by_decoding_s_per_episode': round(baseline / episodes, 3),
                'check_by_fingerprint_s': round(fingerprint, 2),
                'check_by_fingerprint_s_per_episode': round(fingerprint / episodes, 4),
                'speedup': round(baseline / fingerprint, 1),
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
