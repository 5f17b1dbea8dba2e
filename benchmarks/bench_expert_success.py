"""Expert success over the task suite, in-process (no ROS): every variation, seeds 0..N-1.

Each episode runs the task's scripted expert through xarm_motion's KeyframePlanner and the
sim's JointTrajectoryFollower (xarm_sim_bridge.expert, the same planning code as the ROS graph).
Baselines in the same run: the no-action success rate of the same episodes (the success check
must be false), and the real-time pace of the ROS graph (episodes/minute at 1x sim speed).
Also the mean keyframes per expert episode (GNFactor Table 5's "Avg. Keyframes").

Usage (one core per process; split the tasks over the cores):
  taskset -c 0 python benchmarks/bench_expert_success.py [--tasks ...] [--out a.json]
Seeds: 20 per variation for tasks with <= 4 variations, 10 for the others (--seeds N: N for
all); every variation (--sample-large K: K evenly spread variations of push_buttons, push_d and
stack_blocks instead, stack_blocks in whole colour groups). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

os.environ.setdefault('OMP_NUM_THREADS', '1')

from xarm_sim_bridge.expert import (
    InProcessExecutor,
    load_motion_parameters,  # noqa: E402
    run_expert_episode,
)
from xarm_sim_bridge.sim_world import SimConfig, SimWorld  # noqa: E402
from xarm_sim_bridge.tasks import TASKS, start_episode  # noqa: E402

LARGE = ('push_buttons', 'push_d', 'stack_blocks')


def chosen_variations(name: str, sample: int) -> list[int]:
    """All variations of a small task; `sample` evenly spread ones of a large task."""
    n = TASKS[name].variation_count()
    if name not in LARGE or sample <= 0 or sample >= n:
        return list(range(n))
    if name == 'stack_blocks':  # whole colour groups: each count 2, 3, 4 equally often
        groups = max(1, sample // 3)
        colours = [round(i * 19 / max(1, groups - 1)) for i in range(groups)]
        return [3 * c + k for c in colours for k in range(3)]
    return [round(i * (n - 1) / (sample - 1)) for i in range(sample)]


def motion_parameters() -> dict | None:
    """Return the installed xarm_motion trajectory.yaml, if a workspace is sourced."""
    try:
        from ament_index_python.packages import get_package_share_directory

        path = os.path.join(get_package_share_directory('xarm_motion'), 'config', 'trajectory.yaml')
        return load_motion_parameters(path)
    except Exception:  # noqa: BLE001 - fall back to the built-in defaults
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--seeds', type=int, default=0, help='per variation (0: 20 if <= 4 variations, else 10)'
    )
    parser.add_argument('--sample-large', type=int, default=0, help='0: every variation')
    parser.add_argument(
        '--variations', type=int, nargs='*', help='only these (to split one task over cores)'
    )
    parser.add_argument('--tasks', nargs='*', default=list(TASKS))
    parser.add_argument('--out', help='also write the JSON here')
    args = parser.parse_args()
    world = SimWorld(SimConfig())
    executor = InProcessExecutor(world, motion_parameters())
    report = {
        'machine': {
            'cpu': _cpu_model(),
            'python': platform.python_version(),
            'affinity': sorted(os.sched_getaffinity(0)),
        },
        'seeds': args.seeds or '20 if <= 4 variations, else 10',
        'tasks': {},
    }
    for name in args.tasks:
        per_variation, failures = {}, []
        wall = sim = 0.0
        episodes = successes = no_action_successes = 0
        keyframes: list[int] = []
        seeds = args.seeds or (20 if TASKS[name].variation_count() <= 4 else 10)
        chosen = chosen_variations(name, args.sample_large)
        for v in [v for v in chosen if args.variations is None or v in args.variations]:
            ok = 0
            for seed in range(seeds):
                episode = start_episode(world, name, v, seed)
                executor.reset(on_tick=episode.update)
                executor.run_for(0.5)
                no_action_successes += bool(episode.success(world))
                result = run_expert_episode(world, executor, name, v, seed)
                ok += result.success
                if result.success:
                    keyframes.append(len(result.outcomes))
                wall += result.wall_time
                sim += result.sim_time
                if not result.success:
                    bad = [
                        f'{i}:{o.status} {o.reason}'
                        for i, o in enumerate(result.outcomes)
                        if o.status != 'SUCCEEDED'
                    ]
                    failures.append({'variation': v, 'seed': seed, 'aborted': bad})
            per_variation[v] = ok / seeds
            episodes += seeds
            successes += ok
            print(f'{name} v{v}: {ok}/{seeds}', file=sys.stderr, flush=True)
        report['tasks'][name] = {
            'base_task': TASKS[name].base_task or None,
            'seeds_per_variation': seeds,
            'mean_keyframes': sum(keyframes) / max(1, len(keyframes)),
            'variations_run': len(per_variation),
            'variations_total': TASKS[name].variation_count(),
            'episodes': episodes,
            'success_rate': successes / episodes,
            'min_variation_rate': min(per_variation.values()),
            'no_action_success_rate': no_action_successes / episodes,
            'per_variation': per_variation,
            'failures': failures,
            'episodes_per_minute_in_process': 60.0 * episodes / wall,
            'episodes_per_minute_real_time_graph': 60.0 * episodes / sim,
            'mean_sim_seconds': sim / episodes,
            'mean_wall_seconds': wall / episodes,
        }
    world.close()
    text = json.dumps(report, indent=1)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)
    print(text)


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo') as f:
            return next(line.split(':', 1)[1].strip() for line in f if 'model name' in line)
    except (OSError, StopIteration):
        return platform.processor()


if __name__ == '__main__':
    main()
