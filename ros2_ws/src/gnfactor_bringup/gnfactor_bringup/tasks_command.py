"""`ros2 run gnfactor_bringup tasks [--json] [TASK [VARIATION]]`: the simulated task suite.

Lists every task with its variation count and the instruction of each variation; a TASK (and
VARIATION) narrows the listing. A bad task name or variation prints an error and exits 2.
No ROS graph needed.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
from contextlib import contextmanager


@contextmanager
def _stdout_to_stderr():
    # pybullet prints its build time with C printf on import: keep stdout pure (--json).
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 1)
        os.close(saved)


with _stdout_to_stderr():
    from xarm_sim_bridge.tasks import TASKS, UnknownTask, get_task


def listing(task: str | None = None, variation: int | None = None) -> list[dict]:
    """[{name, variations, instructions, base_task}] for all tasks, one task, or one variation.

    Raises UnknownTask or ValueError (bad variation) with a message naming the valid values.
    """
    names = list(TASKS) if task is None else [get_task(task).name]
    out = []
    for name in names:
        t = TASKS[name]
        wanted = range(t.variation_count()) if variation is None else [t.check_variation(variation)]
        out.append(
            {
                'name': name,
                'variations': t.variation_count(),
                'instructions': {str(v): t.instruction(v) for v in wanted},
                # A generalisation task's base (GNFactor Table 6); None for a training task.
                'base_task': t.base_task or None,
                # evaluate's default keyframe budget for the task's policy episodes
                'keyframe_budget': t.keyframe_budget,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the task listing (text or --json); 2 on a bad task name or variation."""
    parser = argparse.ArgumentParser(prog='tasks', description=__doc__.splitlines()[0])
    parser.add_argument('task', nargs='?', help='only this task')
    parser.add_argument('variation', nargs='?', type=int, help='only this variation')
    parser.add_argument('--json', action='store_true', help='machine-readable output')
    args = parser.parse_args(argv)
    try:
        tasks = listing(args.task, args.variation)
    except (UnknownTask, ValueError) as exc:
        print(f'tasks: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(tasks, indent=2))
        return 0
    for t in tasks:
        base = f' (generalisation task of {t["base_task"]})' if t['base_task'] else ''
        print(f'{t["name"]}: {t["variations"]} variations{base}')
        for v, text in t['instructions'].items():
            print(f'  {v:>3}  {text}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
