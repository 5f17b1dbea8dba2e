"""GNFactor's Table 7 ablation on this project's tasks (does the neural field help here).

For each task: demonstrations on train layouts (`collect`, ring views at the keyframes and with
every 10th camera frame: the field's observation-time targets), then two models trained on the
same cache, steps and seeds, differing only in `field.enabled`:

- `gnfactor_no_diffusion`: the config as it is (field on; RGB reconstruction only, since no
  Stable Diffusion weights exist offline: teacher kind none);
- `peract_ablation`: the same with the field off (the PerAct-equivalent: voxel encoder,
  Perceiver, heads).

Every `train.checkpoint_every` steps checkpoint of each is evaluated on validation layouts
(`evaluate --split validation`), the best step per model is chosen there, and only that step is
evaluated on test layouts (`evaluate --split test`, 3 seeds, --episodes per variation and seed,
recorded in its model card). The table (task | PerAct ablation | GNFactor w/o diffusion, mean +-
std over the test seeds) and every figure go to OUT/table7.md and OUT/table7.json. Each stage
resumes: a finished collect, training or evaluation directory is used as it is, so a run can span
sessions (train continues exactly from its newest checkpoint).

Run (the CPU recipe: sim50, 5000 steps; the two models train side by side on 2 cores):
  . scripts/env.sh && python scripts/table7_ablation.py --tasks push_buttons --out runs/table7
Smoke run: --config tiny --demos 2 --iterations 2 --validation-episodes 1 --test-episodes 1
  --seeds 1
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from gnfactor_bringup.process_graph import executable_path
from gnfactor_policy.config import GNFactorConfig

MODELS = ('peract_ablation', 'gnfactor_no_diffusion')


def _run(cmd: list[str], log: Path) -> None:
    """Run a command with its output in `log`; stop the protocol with its tail on failure."""
    _wait([_start(cmd, log)])


def _start(cmd: list[str], log: Path) -> tuple[subprocess.Popen, list[str], Path]:
    """Start a command with its output appended to `log`; returns what `_wait` needs."""
    log.parent.mkdir(parents=True, exist_ok=True)
    print('+', ' '.join(cmd), flush=True)
    with log.open('a') as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT), cmd, log


def _wait(started: list[tuple[subprocess.Popen, list[str], Path]]) -> None:
    """Wait for every started command; stop the protocol with a failed one's log tail."""
    codes = [(proc.wait(), cmd, log) for proc, cmd, log in started]
    for code, cmd, log in codes:
        if code != 0:
            sys.exit(f'failed ({code}): {" ".join(cmd)}\n{log.read_text()[-3000:]}')


def _per_variation(episodes: int, variations: list[int]) -> int:
    """Episodes per variation so that a task and seed get at least `episodes` in all."""
    return -(-episodes // len(variations))


def _results(out: Path) -> dict | None:
    """Return a finished evaluation's results.json, else None (also for an incomplete one)."""
    p = out / 'results.json'
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    return doc if doc.get('complete') else None


def _evaluate(args, task: str, variations: list[int], checkpoint: Path, split: str,
              episodes: int, seeds: int, out: Path, record: bool) -> dict:  # fmt: skip
    doc = _results(out)
    if doc is None:
        if out.exists():  # an interrupted evaluation: evaluate wants a new or empty directory
            import shutil

            shutil.rmtree(out)
        cmd = [
            str(executable_path('gnfactor_bringup', 'evaluate')),
            '--task', task, '--variations', *map(str, variations),
            '--episodes', str(episodes), '--seeds', str(seeds),
            '--agent', 'policy', '--checkpoint', str(checkpoint), '--split', split,
            '--workers', str(args.workers), '--out', str(out),
        ] + (['--record-card'] if record else [])  # fmt: skip
        _run(cmd, out.parent / f'{out.name}.log')
        doc = _results(out)
    return doc['summary'][task]['all']


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--tasks', nargs='+', required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument(
        '--variations', type=int, nargs='+', help='of every task (default: all of each)'
    )
    ap.add_argument('--config', default='sim50', help='the field-on config (YAML or bundled)')
    ap.add_argument('--demos', type=int, default=20, help='demonstrations per variation')
    ap.add_argument('--iterations', type=int, default=None, help="default: the config's")
    ap.add_argument(
        '--validation-episodes', type=int, default=16,
        help='per task and checkpoint (at least; split evenly over the variations)',
    )  # fmt: skip
    ap.add_argument(
        '--test-episodes', type=int, default=25,
        help="per task and seed (at least; Table 7's 25, split evenly over the variations)",
    )  # fmt: skip
    ap.add_argument('--seeds', type=int, default=3, help='test seed groups (mean +- std)')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument(
        '--threads', type=int, default=1,
        help='torch threads per training (the two models train at the same time)',
    )  # fmt: skip
    ap.add_argument(
        '--cache-workers', type=int, default=1, help='processes building each sample cache'
    )
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = GNFactorConfig.from_yaml(args.config)
    configs = {}
    for name in MODELS:
        d = base.to_dict()
        d['name'] = f'{base.name}_{name}'
        d['field']['enabled'] = name != 'peract_ablation'
        configs[name] = out / f'{name}.yaml'
        GNFactorConfig.from_dict(d).to_yaml(configs[name])
    from xarm_sim_bridge.tasks import get_task

    table = {}
    for task in args.tasks:
        variations = args.variations or list(range(get_task(task).variation_count()))
        chosen = ['--variations', *map(str, variations)]
        data = out / task / 'demos'
        if not (data / 'index.json').is_file() or not json.loads(
            (data / 'index.json').read_text()
        ).get('complete'):
            if data.exists():
                import shutil

                shutil.rmtree(data)
            _run([
                str(executable_path('gnfactor_bringup', 'collect')), '--task', task,
                *chosen, '--episodes', str(args.demos * len(variations)),
                '--workers', str(args.workers),
                '--nerf-views', '8', '--nerf-every', '10', '--out', str(data),
            ], out / task / 'collect.log')  # fmt: skip
        # Both models train at the same time (one torch thread each: on 2 cores that is more
        # steps per second in all than one 2-thread run after the other), then every evaluation
        # runs alone, since a free-running simulation's success depends on the machine's load.
        runs = {name: out / task / name for name in MODELS}
        _wait([
            _start([
                str(executable_path('gnfactor_policy', 'train')), '--config', str(configs[name]),
                '--data', str(data), '--out', str(runs[name]), '--threads', str(args.threads),
                '--cache-workers', str(args.cache_workers),
            ] + (['--iterations', str(args.iterations)] if args.iterations else []),
                out / task / f'{name}.train.log')
            for name in MODELS
        ])  # fmt: skip
        validation_episodes = _per_variation(args.validation_episodes, variations)
        test_episodes = _per_variation(args.test_episodes, variations)
        row = {}
        for name in MODELS:
            run = runs[name]
            steps = sorted((run / 'checkpoints').glob('step_*'))
            validation = {
                c.name: _evaluate(
                    args,
                    task,
                    variations,
                    c,
                    'validation',
                    validation_episodes,
                    1,
                    run / 'validation' / c.name,
                    False,
                )  # fmt: skip
                for c in steps
            }
            # The best validation step (the later one on a tie); only it sees the test layouts.
            best = max(steps, key=lambda c: (validation[c.name]['mean'], c.name))
            test = _evaluate(args, task, variations, best, 'test', test_episodes, args.seeds,
                             run / 'test', True)  # fmt: skip
            row[name] = {
                'validation': {k: v['mean'] for k, v in validation.items()},
                'chosen': best.name,
                'test': test,
            }
        table[task] = row
    (out / 'table7.json').write_text(json.dumps(table, indent=1))
    lines = [
        f'Success on test layouts (%), mean +- std over {args.seeds} seed(s), '
        f'at least {args.test_episodes} episode(s) per task and seed (split evenly over the '
        'variations); step chosen on validation layouts.',
        '',
        '| task | PerAct ablation (field off) | GNFactor w/o diffusion (field on) |',
        '|---|---|---|',
    ]
    for task, row in table.items():
        cells = [
            f'{row[m]["test"]["mean"]:.1f} +- {row[m]["test"]["std"]:.1f} ({row[m]["chosen"]})'
            for m in MODELS
        ]
        lines.append(f'| {task} | {cells[0]} | {cells[1]} |')
    (out / 'table7.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
