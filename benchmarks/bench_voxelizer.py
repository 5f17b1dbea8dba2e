"""Voxelizer speed on one core, side by side with a naive dense scatter (PerAct's VoxelGrid).

Prints JSON. Run: `. scripts/env.sh && python benchmarks/bench_voxelizer.py` (one CPU, one
thread; --cpu N picks the core, --repeat the timed iterations per case and process).

Cases:
  frame_640x480_to_message: Image buffers (rgb8 + 16UC1) -> PointCloud2 message, one camera;
  4x128x128_to_message:     four RLBench-sized cameras fused -> PointCloud2 message;
  sparse_to_dense_*:        SparseVoxels -> float32 [10, 100, 100, 100] for the policy, as a
                            fresh array (sparse_to_dense) and in a reused buffer (DenseGrid).
The naive path allocates the 100^3 x 10 grid per frame, scatter-adds every point with torch
(index_add_), divides by the counts and appends index and occupancy channels; the naive
sparse-to-dense builds the index channels per call.

Each implementation runs in its own process, pinned to the same core, in the order ours,
naive, ours (the figures for ours pool both runs): the node's process never imports torch,
and a process that has just run the naive path measures ours 20-30 % slower (its 40 MB grids
leave the allocator and caches in another state).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
import tracemalloc
from types import SimpleNamespace

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_var] = '1'

import numpy as np  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from gnfactor_perception.image_conversion import CameraIntrinsics, camera_frame  # noqa: E402
from gnfactor_perception.synthetic import (  # noqa: E402
    look_at,
    pinhole,
    realsense_like,
    render,
    table_top_scene,
    to_16uc1,
)
from gnfactor_perception.voxelization import (  # noqa: E402
    DenseGrid,
    SparseVoxels,
    VoxelGridSpec,
    Voxelizer,
    _finish,
    sparse_to_dense,
)
from gnfactor_perception.voxelizer_node import cloud_message  # noqa: E402

SPEC = VoxelGridSpec((0.2, -0.5, 0.0, 1.2, 0.5, 1.0), 100)
MIN_DEPTH, MAX_DEPTH = 0.1, 3.0
CASES = (
    'frame_640x480_to_message',
    '4x128x128_to_message',
    'sparse_to_dense_fresh',
    'sparse_to_dense_DenseGrid_update',
)


def camera_messages(eye, width, height, fx, rng):
    """Image-like colour (rgb8) and depth (16UC1) messages of the table-top scene."""
    K = pinhole(width, height, fx)
    T = look_at(eye, (0.6, 0.0, 0.05))
    rgb, depth = render(table_top_scene(), K, T, width, height)
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-25, 26, rgb.shape), 0, 255).astype(np.uint8)
    mm = to_16uc1(realsense_like(depth, rng))
    color = SimpleNamespace(
        data=rgb.tobytes(),
        encoding='rgb8',
        height=height,
        width=width,
        step=3 * width,
        is_bigendian=0,
    )
    depth_msg = SimpleNamespace(
        data=mm.tobytes(),
        encoding='16UC1',
        height=height,
        width=width,
        step=2 * width,
        is_bigendian=0,
    )
    return color, depth_msg, CameraIntrinsics(K, width, height), T


def scenes():
    """Return the one 640x480 camera and the four 128x128 cameras (same inputs in every process)."""
    rng = np.random.default_rng(0)
    one = [camera_messages((1.25, 0.35, 0.75), 640, 480, 615.0, rng)]
    four = [
        camera_messages(eye, 128, 128, 110.0, rng)
        for eye in ((1.5, 0.0, 0.6), (0.6, -0.9, 0.6), (0.6, 0.9, 0.6), (0.65, 0.0, 1.4))
    ]
    return one, four


def to_frames(cameras):
    return [camera_frame(c, d, info, T) for c, d, info, T in cameras]


def ours_message(voxelizer, cameras):
    return cloud_message(voxelizer.voxelize(to_frames(cameras)), SPEC, Header(frame_id='link_base'))


class NaiveDense:
    """PerAct's VoxelGrid recipe: per frame a zeroed N^3 x 10 grid, index_add_, divide."""

    def __init__(self, spec):
        import torch

        self.torch = torch
        n = spec.grid_size
        self.spec = spec
        i, j, k = torch.meshgrid(*[torch.arange(n, dtype=torch.float32)] * 3, indexing='ij')
        self.index = (torch.stack([i, j, k], dim=-1) / n).reshape(-1, 3)  # cached, like PerAct
        self.lower = torch.tensor(spec.lower, dtype=torch.float32)
        self.res = torch.tensor(spec.resolution, dtype=torch.float32)
        self.last_counts = None

    def dense(self, frames):
        torch, n = self.torch, self.spec.grid_size
        pts, feats = [], []
        for f in frames:
            h, w = f.depth.shape
            v, u = torch.meshgrid(
                torch.arange(h, dtype=torch.float32),
                torch.arange(w, dtype=torch.float32),
                indexing='ij',
            )
            K = torch.tensor(f.K, dtype=torch.float32)
            T = torch.tensor(f.T_base_optical, dtype=torch.float32)
            d = torch.from_numpy(f.depth)
            cam = torch.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], -1)
            p = cam.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
            valid = ((d >= MIN_DEPTH) & (d <= MAX_DEPTH)).reshape(-1)
            pts.append(p[valid])
            rgb = torch.from_numpy(f.rgb.copy()).reshape(-1, 3)
            feats.append(rgb[valid].float() / 255 * 2 - 1)
        p, rgb = torch.cat(pts), torch.cat(feats)
        u = (p - self.lower) / self.res
        inside = ((u >= 0) & (u < n)).all(dim=1)
        idx = u[inside].long()
        linear = (idx[:, 0] * n + idx[:, 1]) * n + idx[:, 2]
        values = torch.cat([rgb[inside], p[inside], torch.ones(len(idx), 1)], dim=1)
        # The dense grid: features and count of every cell, zeroed and scattered into per frame.
        summed = torch.zeros(n**3, 7).index_add_(0, linear, values)
        counts = summed[:, 6:]
        self.last_counts = counts[:, 0].numpy()
        grid = torch.cat(
            [summed[:, :6] / counts.clamp(min=1), self.index, (counts > 0).float()], dim=1
        )
        return grid.reshape(n, n, n, 10).permute(3, 0, 1, 2).contiguous().numpy()

    def message(self, cameras):
        flat = self.dense(to_frames(cameras)).reshape(10, -1)
        occupied = np.flatnonzero(flat[9])
        sparse = SparseVoxels(
            occupied,
            np.ones(len(occupied), np.int64),
            np.ascontiguousarray(flat[0:3, occupied].T),
            np.ascontiguousarray(flat[3:6, occupied].T),
        )
        return cloud_message(sparse, SPEC, Header(frame_id='link_base'))


def naive_sparse_to_dense(sparse, spec):
    """Dense from sparse the plain way: zeros, index channels built per call, scatter."""
    n = spec.grid_size
    out = np.zeros((10, n, n, n), np.float32)
    out[6:9] = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing='ij')) / np.float32(n)
    flat = out.reshape(10, -1)
    flat[0:3, sparse.indices] = sparse.rgb.T
    flat[3:6, sparse.indices] = sparse.xyz.T
    flat[9, sparse.indices] = 1.0
    return out


def timed(fn):
    wall, cpu = time.perf_counter(), time.thread_time()
    result = fn()
    return result, time.perf_counter() - wall, time.thread_time() - cpu


def samples(fn, repeat):
    """(wall, cpu) seconds of `repeat` calls after one warm-up call."""
    fn()
    return [timed(fn)[1:] for _ in range(repeat)]


def median_ms(fn, runs=20):
    return round(1e3 * statistics.median(timed(fn)[2] for _ in range(runs)), 3)


def peak_bytes(fn):
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def run_ours(repeat):
    """Time our path and measure its memory (this process never imports torch, like the node)."""
    one, four = scenes()
    voxelizer = Voxelizer(SPEC, MIN_DEPTH, MAX_DEPTH)
    sparse_one = voxelizer.voxelize(to_frames(one))
    sparse_four = voxelizer.voxelize(to_frames(four))
    grid = DenseGrid(SPEC)
    flip = [sparse_one, sparse_four]  # DenseGrid updates alternate two scenes

    def update():
        flip.reverse()
        return grid.update(flip[0])

    result = {
        'times': {
            'frame_640x480_to_message': samples(lambda: ours_message(voxelizer, one), repeat),
            '4x128x128_to_message': samples(lambda: ours_message(voxelizer, four), repeat),
            'sparse_to_dense_fresh': samples(lambda: sparse_to_dense(sparse_one, SPEC), repeat),
            'sparse_to_dense_DenseGrid_update': samples(update, repeat),
        }
    }
    single = Voxelizer(SPEC, MIN_DEPTH, MAX_DEPTH)
    single.voxelize(to_frames(one))
    result['memory'] = {
        'voxelizer_steady_state_bytes (one 640x480 + four 128x128 cameras cached)': (
            voxelizer.nbytes
        ),
        'voxelizer_steady_state_bytes_one_640x480_camera': single.nbytes,
        'peak_transient_bytes_per_640x480_frame': peak_bytes(lambda: ours_message(voxelizer, one)),
        'cloud_message_bytes_640x480': 40 * len(sparse_one),
        'DenseGrid_bytes': grid.array.nbytes,
    }
    result['limits'] = limits(voxelizer, one)
    return result


def run_naive(repeat):
    """Time the naive path and check how its output agrees with ours."""
    import torch

    torch.set_num_threads(1)
    one, four = scenes()
    naive = NaiveDense(SPEC)
    voxelizer = Voxelizer(SPEC, MIN_DEPTH, MAX_DEPTH)
    sparse_one = voxelizer.voxelize(to_frames(one))
    result = {
        'times': {
            'frame_640x480_to_message': samples(lambda: naive.message(one), repeat),
            '4x128x128_to_message': samples(lambda: naive.message(four), repeat),
            'sparse_to_dense_fresh': samples(
                lambda: naive_sparse_to_dense(sparse_one, SPEC), repeat
            ),
            'sparse_to_dense_DenseGrid_update': samples(
                lambda: naive_sparse_to_dense(sparse_one, SPEC), repeat
            ),
        }
    }
    result['agreement'] = {
        'scene_640x480': agreement(voxelizer.voxelize(to_frames(one)), naive, to_frames(one)),
        'scene_4x128x128': agreement(voxelizer.voxelize(to_frames(four)), naive, to_frames(four)),
    }
    result['agreement']['scene_640x480']['pixels'] = 640 * 480
    result['agreement']['scene_4x128x128']['pixels'] = 4 * 128 * 128
    return result


def agreement(sparse, naive, frames):
    """How the naive dense grid and ours agree: cells, counts and values where counts agree.

    The two compute a point's cell with different float32 roundings, so a point within ~1e-7
    of a cell face may fall on the other side (and shift two cells' means).
    """
    flat = naive.dense(frames).reshape(10, -1)
    naive_cells = np.flatnonzero(flat[9])
    common = np.intersect1d(naive_cells, sparse.indices)
    at = np.searchsorted(sparse.indices, common)
    same = naive.last_counts[common] == sparse.counts[at]
    return {
        'points_in_bounds': int(sparse.counts.sum()),
        'cells_ours': int(len(sparse)),
        'cells_naive': int(len(naive_cells)),
        'cells_common': int(len(common)),
        'cells_with_equal_counts': int(same.sum()),
        'max_abs_diff_xyz_m_equal_counts': float(
            np.abs(flat[3:6, common[same]].T - sparse.xyz[at[same]]).max()
        ),
        'max_abs_diff_rgb_equal_counts': float(
            np.abs(flat[0:3, common[same]].T - sparse.rgb[at[same]]).max()
        ),
    }


def limits(voxelizer, cameras):
    """Measure what bounds the 640x480 figure: stages, memory bandwidth, numpy's sort, bincount."""
    frames = to_frames(cameras)
    points = voxelizer._frame_points(frames[0])
    sparse = _finish(*points, SPEC, voxelizer._slot)
    n = len(points[0])
    big = np.ones(16 * 2**20, np.float32)
    dst = np.empty_like(big)
    bandwidth = 2 * big.nbytes / min(timed(lambda: np.copyto(dst, big))[1] for _ in range(10))
    keys = points[0].copy()
    ids = np.sort(keys) // 8
    pixels = frames[0].depth.size
    # Bytes a frame must at least move: the images in (5 B/px), the per-camera tables read
    # (depth interval 8 B/px; scale 12 B/px at the selected pixels) and the cloud out.
    floor_bytes = 5 * pixels + 8 * pixels + 12 * n + 40 * len(sparse)
    return {
        'stages_cpu_ms': {
            'image_conversion': median_ms(lambda: to_frames(cameras)),
            'select_pixels_and_cell_indices': median_ms(lambda: voxelizer._frame_points(frames[0])),
            'sort_and_per_cell_sums': median_ms(lambda: _finish(*points, SPEC, voxelizer._slot)),
            'pointcloud2_message': median_ms(
                lambda: cloud_message(sparse, SPEC, Header(frame_id='link_base'))
            ),
        },
        'copy_bandwidth_GB_per_s': round(bandwidth / 1e9, 2),
        'bandwidth_floor_ms': round(1e3 * floor_bytes / bandwidth, 3),
        'points': n,
        'np_sort_int32_of_the_points_ms': median_ms(lambda: np.sort(keys)),
        'np_bincount_float64_of_the_points_ms': median_ms(lambda: np.bincount(ids, points[1][0])),
    }


def summary(seconds):
    ms = sorted(1e3 * s for s in seconds)
    return {
        'median_ms': round(statistics.median(ms), 3),
        'p10_ms': round(ms[len(ms) // 10], 3),
        'p90_ms': round(ms[(9 * len(ms)) // 10], 3),
        'runs': len(ms),
    }


def child(impl, cpu, repeat):
    """Run one implementation in a fresh process pinned to `cpu`; its JSON result."""
    out = subprocess.run(
        [
            sys.executable,
            os.path.abspath(__file__),
            '--child',
            impl,
            '--cpu',
            str(cpu),
            '--repeat',
            str(repeat),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cpu', type=int, default=0, help='core to pin to')
    parser.add_argument('--repeat', type=int, default=30, help='timed iterations per case')
    parser.add_argument('--child', choices=('ours', 'naive'), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    os.sched_setaffinity(0, {args.cpu})
    if args.child:
        run = run_ours if args.child == 'ours' else run_naive
        json.dump(run(args.repeat), sys.stdout)
        return
    load_before = os.getloadavg()
    first, naive, second = (
        child(impl, args.cpu, args.repeat) for impl in ('ours', 'naive', 'ours')
    )
    results = {
        'machine': {
            'cpu': _cpu_model(),
            'python': platform.python_version(),
            'numpy': np.__version__,
            'pinned_cpu': args.cpu,
            'loadavg_before': [round(v, 2) for v in load_before],
            'loadavg_after': [round(v, 2) for v in os.getloadavg()],
        }
    }
    for case in CASES:
        ours_times = first['times'][case] + second['times'][case]
        naive_times = naive['times'][case]
        row = {
            'ours_wall': summary([w for w, _ in ours_times]),
            'ours_cpu': summary([c for _, c in ours_times]),
            'naive_wall': summary([w for w, _ in naive_times]),
            'naive_cpu': summary([c for _, c in naive_times]),
        }
        row['speedup_cpu'] = round(row['naive_cpu']['median_ms'] / row['ours_cpu']['median_ms'], 2)
        row['speedup_wall'] = round(
            row['naive_wall']['median_ms'] / row['ours_wall']['median_ms'], 2
        )
        results[case] = row
    results['agreement'] = naive['agreement']
    results['memory'] = second['memory']
    results['limits'] = second['limits']
    json.dump(results, sys.stdout, indent=2)
    print()


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


if __name__ == '__main__':
    main()
