#!/usr/bin/env python3
"""Per task: the 128x128 camera's render time and the sim's real-time factor with its scene.

In-process (no ROS), one core: each task's scene (variation 0, seed 0) is built in a SimWorld;
then the cost of one 100 Hz control tick (4 physics steps, the arm held, as the sim runs it)
and of one 128x128 RGB-D render of the sim camera are timed. The real-time factor of the sim
node's loop at 128x128 x 30 Hz is 1 s / (100 ticks + 30 renders); >= 1 keeps real time.
Baseline in the same run: the empty table (no task bodies). Prints JSON.

Usage: taskset -c 0 python benchmarks/bench_task_scenes.py [--renders 30] [--ticks 300]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')

from gnfactor_policy.card import machine_description  # noqa: E402
from xarm_sim_bridge.camera_model import PinholeCamera, look_at  # noqa: E402
from xarm_sim_bridge.sim_world import SimConfig, SimWorld  # noqa: E402
from xarm_sim_bridge.tasks import TASKS, start_episode  # noqa: E402

CAMERA_RATE = 30.0  # Hz, the goal for the 128x128 camera
CONTROL_RATE = 100.0  # Hz


def timings(world: SimWorld, camera: PinholeCamera, renders: int, ticks: int) -> dict:
    """Return render and control-tick costs (ms) and the real-time factor at 30 Hz."""
    world.render(camera)  # first render builds the renderer's caches
    t0 = time.perf_counter()
    for _ in range(renders):
        world.render(camera)
    render_ms = (time.perf_counter() - t0) / renders * 1e3
    t0 = time.perf_counter()
    for _ in range(ticks):
        world.step(4)
        world.joint_state()
    tick_ms = (time.perf_counter() - t0) / ticks * 1e3
    second_ms = CONTROL_RATE * tick_ms + CAMERA_RATE * render_ms
    return {
        'render_128_ms': round(render_ms, 2),
        'max_camera_hz': round(1e3 / render_ms, 1),
        'control_tick_ms': round(tick_ms, 3),
        'real_time_factor_128x128_30hz': round(1e3 / second_ms, 2),
        'bodies': len(world.objects),
    }


def main() -> None:
    """Time every task's scene and the empty table; print JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--renders', type=int, default=30)
    ap.add_argument('--ticks', type=int, default=300)
    args = ap.parse_args()
    camera = PinholeCamera.centred(128, 128, 110.0, look_at([1.1, 0, 0.55], [0.45, 0, 0.05]))
    world = SimWorld(SimConfig())
    report = {
        'machine': {**machine_description(), 'affinity': sorted(os.sched_getaffinity(0))},
        'baseline_empty_table': timings(world, camera, args.renders, args.ticks),
        'tasks': {},
    }
    for name in TASKS:
        start_episode(world, name, 0, 0)
        report['tasks'][name] = timings(world, camera, args.renders, args.ticks)
    world.close()
    slowest = min(report['tasks'].items(), key=lambda kv: kv[1]['real_time_factor_128x128_30hz'])
    report['slowest_task'] = {'task': slowest[0], **slowest[1]}
    print(json.dumps(report, indent=1))


if __name__ == '__main__':
    main()
