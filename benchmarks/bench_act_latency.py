"""Latency of the act node's path: voxel cloud stamp -> keyframe messages ready to publish.

Prints JSON. Run: `. scripts/env.sh && python benchmarks/bench_act_latency.py` (one core, one
torch thread; --cpu N picks the core, --repeat the timed keyframes, --skip-full, --only NAME).

Each case runs in its own process pinned to one core, with a random checkpoint of its config
saved and loaded through `PolicyRunner.from_checkpoint` (the node's loader), and times exactly
what `act` does per keyframe: a /gnfactor/voxels PointCloud2 stamped now (15k occupied cells,
the voxelizer's own message builder) -> `decode_cloud` -> `predict` (dense grid, proprio,
cached instruction, forward, argmax decode, top-20 cells) -> PoseStamped + JointState +
MarkerArray built; latency = ROS-clock time then minus the cloud's stamp. DDS transport of the
cloud (about 1 ms for 0.6 MB over shared memory) is not included.

The naive baseline is the straightforward path in the same run: fp32 contiguous tensors, no
BatchNorm folding, a fresh dense grid per cloud (`sparse_to_dense`) and the instruction encoded
again for every keyframe (no cache).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_var] = '1'

CASES = {  # name: (config, precision, naive baseline too, repeats cap)
    'tiny': ('tiny', 'fp32', True, None),
    'sim50_bf16': ('sim50', 'bf16', True, None),  # the shipped config
    'sim50_fp32': ('sim50', 'fp32', False, None),
    'small_bf16': ('small', 'bf16', True, None),
    'small_fp32': ('small', 'fp32', False, None),
    'full_bf16': ('full', 'bf16', False, 1),
}


def _shipped_refinement() -> int:
    """act.yaml's translation_refinement (the act path decodes as the node does)."""
    import yaml

    from gnfactor_bringup.process_graph import share_path

    doc = yaml.safe_load(open(share_path('gnfactor_policy', 'config', 'act.yaml')))
    return int(doc['/**']['ros__parameters'].get('translation_refinement', 0))


def _case(name: str, naive: bool, repeat: int) -> dict:
    import numpy as np
    import rclpy
    import torch
    from std_msgs.msg import Header

    from gnfactor_perception.voxelization import SparseVoxels, sparse_to_dense
    from gnfactor_perception.voxelizer_node import cloud_message
    from gnfactor_policy import act_node
    from gnfactor_policy.checkpoint import load_model, save_checkpoint
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel
    from gnfactor_policy.policy_runner import PolicyRunner

    torch.set_num_threads(1)
    config, precision, _, cap = CASES[name]
    repeat = min(repeat, cap) if cap else repeat
    cfg = GNFactorConfig.from_yaml(config)
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        ck = save_checkpoint(os.path.join(tmp, 'ck'), GNFactorModel(cfg, with_field=False), cfg)
        t0 = time.perf_counter()
        if naive:  # the same weights, unfolded, fp32 contiguous
            model, cfg, _ = load_model(ck)
            runner = PolicyRunner(model, cfg, 'cpu', 'fp32', fold_bn=False)
        else:
            runner = PolicyRunner.from_checkpoint(
                str(ck),
                cfg.model.scene_bounds,
                cfg.model.grid_size,
                'cpu',
                precision,
                refine_radius=_shipped_refinement(),
            )
        load_s = time.perf_counter() - t0
    if naive:  # no instruction cache, a fresh dense grid per cloud
        inner = runner.encoder.inner
        runner.instruction_features = lambda text: inner.encode([text])

        class FreshGrid:
            def __init__(self, spec):
                self.spec = spec

            def update(self, sparse):
                return sparse_to_dense(sparse, self.spec)

        runner.grid = FreshGrid(runner.spec)
    spec = runner.spec
    rng = np.random.default_rng(0)
    idx = np.unique(rng.integers(0, spec.num_cells, min(15000, spec.num_cells // 2)))
    sparse = SparseVoxels(
        idx,
        np.ones(len(idx), np.int64),
        rng.uniform(-1, 1, (len(idx), 3)).astype(np.float32),
        spec.cell_centres(spec.unravel_index(idx)).astype(np.float32),
    )
    rclpy.init()
    node = rclpy.create_node('bench_act')
    clock = node.get_clock()
    t0 = time.perf_counter()
    runner.warm_up()
    warm_s = time.perf_counter() - t0
    instruction = 'put the red block on the green block'
    runner.instruction_features(instruction)
    lat, parts = [], []
    for i in range(repeat):
        stamp = clock.now()
        msg = cloud_message(sparse, spec, Header(stamp=stamp.to_msg(), frame_id='link_base'))
        sp = runner.decode_cloud(msg)
        pred = runner.predict(sp, instruction, 0.0, i)
        out_stamp = clock.now().to_msg()
        act_node.ActNode._markers(type('N', (), {'runner': runner})(), pred, out_stamp)
        lat.append((clock.now().nanoseconds - stamp.nanoseconds) * 1e-6)
        parts.append(pred.timings_ms)
    node.destroy_node()
    rclpy.shutdown()
    med = {k: round(statistics.median(p[k] for p in parts), 1) for k in parts[0]}
    return {
        'case': name,
        'config': config,
        'precision': 'fp32' if naive else precision,
        'path': 'naive' if naive else 'act',
        'grid': cfg.model.grid_size,
        'occupied_cells': int(len(idx)),
        'repeats': repeat,
        'latency_ms_median': round(statistics.median(lat), 1),
        'latency_ms_min': round(min(lat), 1),
        'latency_ms_max': round(max(lat), 1),
        'breakdown_ms_median': med,
        'checkpoint_load_s': round(load_s, 2),
        'warmup_s': round(warm_s, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cpu', type=int, default=0)
    ap.add_argument('--repeat', type=int, default=15)
    ap.add_argument('--skip-full', action='store_true')
    ap.add_argument('--only', default='')
    ap.add_argument('--_case', default='')
    ap.add_argument('--_naive', action='store_true')
    a = ap.parse_args()
    if a._case:
        os.sched_setaffinity(0, {a.cpu})
        print(json.dumps(_case(a._case, a._naive, a.repeat)))
        return
    import torch

    results = []
    for name, (_, _, with_naive, _) in CASES.items():
        if (a.only and name != a.only) or (a.skip_full and name.startswith('full')):
            continue
        for naive in [False, True] if with_naive else [False]:
            cmd = [
                sys.executable,
                __file__,
                '--_case',
                name,
                '--cpu',
                str(a.cpu),
                '--repeat',
                str(a.repeat),
            ]
            out = subprocess.run(
                cmd + (['--_naive'] if naive else []), capture_output=True, text=True
            )
            if out.returncode:
                results.append({'case': name, 'naive': naive, 'error': out.stderr[-2000:]})
            else:
                results.append(json.loads(out.stdout.strip().splitlines()[-1]))
    cpu = next(
        (
            line.split(':', 1)[1].strip()
            for line in open('/proc/cpuinfo')
            if line.startswith('model name')
        ),
        '',
    )
    print(
        json.dumps(
            {
                'machine': {
                    'cpu': cpu,
                    'cores_used': 1,
                    'torch_threads': 1,
                    'python': platform.python_version(),
                    'torch': torch.__version__,
                    'cuda': torch.cuda.is_available(),
                    'load_average': os.getloadavg(),
                },
                'goal': 'small (shipped candidate) median <= 150 ms on one CPU core',
                'results': results,
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
