#!/usr/bin/env python3
"""Sim real-time factor with /joint_states at 100 Hz and RGB-D at several profiles; prints JSON.

Runs the installed `sim` node as its own process with realtime:=false (as fast as it can,
publishing /clock) for each camera profile and rate, and measures, from a subscriber process:
real-time factor = sim seconds / wall seconds, joint-state and image rates per sim second. A
profile keeps real time when the factor is >= 1 (with realtime:=true the sim then paces to the
wall clock). The in-process cost of one physics control tick and of one render (the sim's
floor, no ROS) is measured alongside as the baseline.

Usage: python benchmarks/bench_sim.py [--seconds 8]   (needs `. scripts/env.sh`)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time

PROFILES = [
    (128, 128, 110.0, 30.0),
    (640, 480, 615.0, 30.0),
    (640, 480, 615.0, 15.0),
    (640, 480, 615.0, 10.0),
    (640, 480, 615.0, 5.0),
    (0, 0, 0.0, 0.0),
]


def in_process_floor() -> dict:
    from xarm_sim_bridge.camera_model import PinholeCamera, look_at
    from xarm_sim_bridge.sim_world import SimConfig, SimWorld

    world = SimWorld(SimConfig())
    t0 = time.perf_counter()
    for _ in range(200):
        world.step(4)
        world.joint_state()
    tick = (time.perf_counter() - t0) / 200
    out = {'control_tick_ms': round(tick * 1e3, 3)}
    for w, h, f in ((128, 128, 110.0), (640, 480, 615.0)):
        cam = PinholeCamera.centred(w, h, f, look_at([1.1, 0, 0.55], [0.45, 0, 0.05]))
        world.render(cam)
        t0 = time.perf_counter()
        for _ in range(10):
            world.render(cam)
        out[f'render_{w}x{h}_ms'] = round((time.perf_counter() - t0) / 10 * 1e3, 2)
    world.close()
    return out


def measure(profile, seconds: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState

    from gnfactor_bringup.process_graph import NodeProcess, ProcessGraph, share_path

    width, height, focal, rate = profile
    params = {
        'realtime': False,
        'camera_rate': rate,
        'calibration_file': os.path.join(tempfile.mkdtemp(), 'cam.yaml'),
    }
    if rate:
        params.update(image_width=width, image_height=height, focal_length=focal)
    counts = {'joint_states': 0, 'images': 0}
    clock: list[tuple[float, float]] = []
    node = rclpy.create_node('bench_sim_probe')
    node.create_subscription(
        JointState,
        '/joint_states',
        lambda m: counts.__setitem__('joint_states', counts['joint_states'] + 1),
        100,
    )
    node.create_subscription(
        Image,
        '/camera/camera/color/image_raw',
        lambda m: counts.__setitem__('images', counts['images'] + 1),
        10,
    )
    node.create_subscription(
        Clock,
        '/clock',
        lambda m: clock.append((time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)),
        qos_profile_sensor_data,
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    sim = NodeProcess(
        'xarm_sim_bridge', 'sim', [share_path('xarm_sim_bridge', 'config', 'sim.yaml')], params
    )
    with ProcessGraph([sim]):
        deadline = time.monotonic() + 30
        while len(clock) < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # warm-up
        c0, n0 = clock[-1], dict(counts)
        time.sleep(seconds)
        c1, n1 = clock[-1], dict(counts)
    executor.shutdown()
    node.destroy_node()
    sim_s, wall_s = c1[1] - c0[1], c1[0] - c0[0]
    rtf = sim_s / wall_s
    return {
        'profile': f'{width}x{height}@{rate:g}Hz' if rate else 'no camera',
        'real_time_factor': round(rtf, 2),
        'keeps_real_time': rtf >= 1.0,
        'joint_states_per_sim_s': round((n1['joint_states'] - n0['joint_states']) / sim_s, 1),
        'images_per_sim_s': round((n1['images'] - n0['images']) / sim_s, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=8.0)
    args = parser.parse_args()
    import rclpy

    rclpy.init()
    results = [measure(p, args.seconds) for p in PROFILES]
    rclpy.shutdown()
    best_640 = max(
        (p[3] for p, r in zip(PROFILES, results) if p[0] == 640 and r['keeps_real_time']),
        default=0.0,
    )
    print(
        json.dumps(
            {
                'benchmark': 'sim real-time factor, /joint_states 100 Hz + RGB-D',
                'machine': {
                    'cpu': platform.processor() or platform.machine(),
                    'cores': os.cpu_count(),
                    'python': platform.python_version(),
                },
                'in_process_floor': in_process_floor(),
                'node': results,
                'highest_640x480_rate_in_real_time_hz': best_640,
            },
            indent=2,
        )
    )


if __name__ == '__main__':
    main()
