"""Expert success over the task suite, in-process (no ROS): per task and variation, 20 seeds.

Each episode runs the task's scripted expert through xarm_motion's KeyframePlanner and the
sim's JointTrajectoryFollower (xarm_sim_bridge.expert, the same planning code as the ROS graph).
Baselines in the same run: the no-action success rate of the same episodes (the success check
must be false), and the real-time pace of the ROS graph (episodes/minute at 1x sim speed).

Usage (single core):
  taskset -c 0 python benchmarks/bench_expert_success.py [--seeds 20] [--sample-large 10]
Small tasks run every variation; push_buttons and stack_blocks run --sample-large variations
spread evenly over their list (stack_blocks: whole colour groups, so every count is covered).
Prints JSON.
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

LARGE = ('push_buttons', 'stack_blocks')


def chosen_variations(name: str, sample: int) -> list[int]:
    """All variations of a small task; `sample` evenly spread ones of a large task."""
    n = TASKS[name].variation_count()
    if name not in LARGE or sample >= n:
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
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--sample-large', type=int, default=10)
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
        'seeds': args.seeds,
        'tasks': {},
    }
    for name in args.tasks:
        per_variation, failures = {}, []
        wall = sim = 0.0
        episodes = successes = no_action_successes = 0
        for v in chosen_variations(name, args.sample_large):
            ok = 0
            for seed in range(args.seeds):
                episode = start_episode(world, name, v, seed)
                executor.reset(on_tick=episode.update)
                executor.run_for(0.5)
                no_action_successes += bool(episode.success(world))
                result = run_expert_episode(world, executor, name, v, seed)
                ok += result.success
                wall += result.wall_time
                sim += result.sim_time
                if not result.success:
                    bad = [
                        f'{i}:{o.status} {o.reason}'
                        for i, o in enumerate(result.outcomes)
                        if o.status != 'SUCCEEDED'
                    ]
                    failures.append({'variation': v, 'seed': seed, 'aborted': bad})
            per_variation[v] = ok / args.seeds
            episodes += args.seeds
            successes += ok
            print(f'{name} v{v}: {ok}/{args.seeds}', file=sys.stderr, flush=True)
        report['tasks'][name] = {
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
