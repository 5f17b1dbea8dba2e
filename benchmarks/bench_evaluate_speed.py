"""Policy evaluation speed by sim pacing (`evaluate --sim-speed`), on the same layouts.

Runs the installed `evaluate` with the policy on one checkpoint several times, once per
`--sim-speed`, and prints JSON per setting: the command's wall time, the episodes' wall time,
the worker graphs' start-up (sim ready -> act ready), act's inference per keyframe (median), the
success rate and which episodes differ from the baseline. The naive baseline is `--sim-speed 0`:
the sim as fast as it can, as evaluate ran before the option existed.

Run: cd /work/main && . scripts/env.sh && python benchmarks/bench_evaluate_speed.py \
  --checkpoint ros2_ws/src/gnfactor_policy/checkpoints/sim50_push_buttons \
  --task push_buttons --variations 1 3 4 5 --episodes 4 --speeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import tempfile
from pathlib import Path

from gnfactor_bringup.process_graph import executable_path

STAMP = re.compile(r'^\[\w+\] \[(\d+\.\d+)\]')


def _first_stamp(log: Path, text: str) -> float | None:
    for line in log.read_text(errors='replace').splitlines():
        m = STAMP.match(line)
        if m and text in line:
            return float(m.group(1))
    return None


def startup_seconds(logs: Path) -> list[float]:
    """Per worker: wall s from `sim ready` to act's policy line (the graph can serve episodes)."""
    out = []
    for worker in sorted(logs.glob('worker_*')):
        sim = _first_stamp(worker / 'sim.log', 'sim ready')
        act = _first_stamp(worker / 'act.log', 'warm-up forward took')
        if sim is not None and act is not None:
            out.append(round(act - sim, 1))
    return out


def run(args, speed: float, out: Path, domain: int) -> dict:
    cmd = [
        str(executable_path('gnfactor_bringup', 'evaluate')),
        '--task', args.task, '--variations', *map(str, args.variations),
        '--episodes', str(args.episodes), '--seeds', '1', '--agent', 'policy',
        '--checkpoint', args.checkpoint, '--split', args.split, '--workers', str(args.workers),
        '--sim-speed', str(speed), '--domain-id', str(domain), '--out', str(out),
    ]  # fmt: skip
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    doc = json.loads((out / 'results.json').read_text())
    episodes = doc['episodes']
    inference = [k['inference_ms'] for e in episodes for k in e['keyframes'] if 'inference_ms' in k]
    return {
        'sim_speed': speed,
        'command_wall_s': doc['wall_seconds'],
        'episodes_wall_s': round(sum(e['wall_seconds'] for e in episodes), 1),
        'episodes_sim_s': round(sum(e['sim_seconds'] for e in episodes), 1),
        'startup_s_per_worker': startup_seconds(out / '.logs'),
        'keyframes': len(inference),
        'inference_ms_median': round(statistics.median(inference), 1) if inference else None,
        'success_percent': doc['summary'][args.task]['all']['mean'],
        'successes': {f'v{e["variation"]}_s{e["seed"]}': e['success'] for e in episodes},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument('--task', default='push_buttons')
    ap.add_argument('--variations', type=int, nargs='+', default=[1, 3, 4, 5])
    ap.add_argument('--episodes', type=int, default=4, help='per variation')
    ap.add_argument('--split', default='validation')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--speeds', type=float, nargs='+', default=[0.0, 1.0, 2.0])
    ap.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '60')))
    args = ap.parse_args()
    args.checkpoint = str(Path(args.checkpoint).absolute())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, speed in enumerate(args.speeds):
            rows.append(run(args, speed, Path(tmp) / f'speed_{i}', args.domain))
    base = rows[0]['successes']
    for row in rows:
        row['episodes_differing_from_first'] = sum(
            row['successes'][k] != base[k] for k in base if k in row['successes']
        )
        del row['successes']
    print(
        json.dumps(
            {
                'machine': f'{platform.processor() or platform.machine()}, {os.cpu_count()} cpus',
                'checkpoint': args.checkpoint,
                'episodes': args.episodes * len(args.variations),
                'workers': args.workers,
                'runs': rows,
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
