#!/usr/bin/env python3
"""Keyframe planning latency (IK + Ruckig + sampling) on one core; prints JSON.

Keyframes are random reachable link_tcp poses over the table (tool roughly down, up to 30 deg
tilt, any yaw), executed one after another as a policy would: each plan starts from the
previous keyframe's joints. `ours` is xarm_motion's KeyframePlanner (warm-started damped least
squares CLIK on Pinocchio, Ruckig, 100 Hz sampling); `naive` solves the same IK with
scipy.optimize.least_squares from the zero configuration (finite-difference Jacobian).

Usage: python benchmarks/bench_motion_planning.py [--keyframes 500]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from xarm_motion.keyframe_execution import Keyframe, KeyframePlanner
from xarm_motion.kinematics import ArmKinematics
from xarm_motion.trajectory_planning import JointLimits, JointMotionPlanner

HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])


def random_keyframes(n: int, rng: np.random.Generator, kin: ArmKinematics) -> list[Keyframe]:
    out = []
    shoulder = np.array([0.0, 0.0, 0.267])
    while len(out) < n:
        position = rng.uniform([0.25, -0.35, 0.03], [0.6, 0.35, 0.4])
        if np.linalg.norm(position - shoulder) > 0.62:
            continue  # beyond the xArm6's comfortable reach with the tool tilted

        tilt = Rotation.from_rotvec(
            np.append(rng.normal(0, 1, 2), 0) / 3 * np.radians(rng.uniform(0, 30))
        )
        rot = (
            tilt
            * Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
            * Rotation.from_euler('z', rng.uniform(-150, 150), degrees=True)
        )
        out.append(Keyframe(position, rot.as_quat(), bool(rng.integers(2)), bool(rng.integers(2))))
    return out


def naive_ik(kin: ArmKinematics, target: np.ndarray) -> np.ndarray:
    def residual(q):
        T = kin.fk(q)
        return np.concatenate(
            [
                T[:3, 3] - target[:3, 3],
                0.1 * Rotation.from_matrix(T[:3, :3].T @ target[:3, :3]).as_rotvec(),
            ]
        )

    return least_squares(residual, np.zeros(kin.dof), bounds=(kin.lower, kin.upper)).x


def stats(samples: list[float]) -> dict:
    a = np.asarray(samples) * 1e3
    return {
        'median_ms': round(float(np.median(a)), 3),
        'p99_ms': round(float(np.percentile(a, 99)), 3),
        'mean_ms': round(float(a.mean()), 3),
        'max_ms': round(float(a.max()), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--keyframes', type=int, default=500)
    args = parser.parse_args()
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    rng = np.random.default_rng(0)
    kin = ArmKinematics()
    planner = KeyframePlanner(kin, JointMotionPlanner(JointLimits.uniform(kin.dof)))
    keyframes = random_keyframes(args.keyframes, rng, kin)

    q = HOME.copy()
    ours, ik_only, refused, durations = [], [], [], []
    for kf in keyframes:
        t0 = time.perf_counter()
        try:
            plan = planner.plan(kf, q)
        except ValueError:
            refused.append(time.perf_counter() - t0)
            continue
        ours.append(time.perf_counter() - t0)
        durations.append(plan.trajectory.duration)
        t1 = time.perf_counter()
        kin.solve(kf.matrix(), q)
        ik_only.append(time.perf_counter() - t1)
        q = plan.goal

    naive, naive_fail = [], 0
    motion = JointMotionPlanner(JointLimits.uniform(kin.dof))
    q = HOME.copy()
    for kf in keyframes[: max(50, args.keyframes // 10)]:
        t0 = time.perf_counter()
        goal = naive_ik(kin, kf.matrix())
        motion.plan([q, goal])
        naive.append(time.perf_counter() - t0)
        err = np.linalg.norm(kin.fk(goal)[:3, 3] - kf.position)
        naive_fail += int(err > 1e-3)
        q = goal

    print(
        json.dumps(
            {
                'benchmark': 'keyframe planning (IK + Ruckig + 100 Hz sampling), one core',
                'machine': {
                    'cpu': platform.processor() or platform.machine(),
                    'cores_used': 1,
                    'python': platform.python_version(),
                },
                'keyframes': len(keyframes),
                'ours': {
                    **stats(ours),
                    'planned': len(ours),
                    'mean_motion_s': round(float(np.mean(durations)), 3),
                },
                'ours_refused_unreachable': {
                    **(stats(refused) if refused else {}),
                    'count': len(refused),
                },
                'ours_ik_only': stats(ik_only),
                'naive_least_squares_from_zero': {
                    **stats(naive),
                    'keyframes': len(naive),
                    'failed_over_1mm': naive_fail,
                },
                'goal': {'median_ms': 2.0, 'p99_ms': 10.0},
                'speedup_median': round(float(np.median(naive) / np.median(ours)), 1),
            },
            indent=2,
        )
    )


if __name__ == '__main__':
    main()
