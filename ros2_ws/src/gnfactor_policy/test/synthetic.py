"""Test helpers: a reference voxelizer and small synthetic episodes (tests only)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gnfactor_policy.data import CameraView, Episode, Frame


def look_at(eye, target) -> np.ndarray:
    """T_base_optical of a camera at eye looking at target (optical z forward, y down)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], 1)
    T[:3, 3] = eye
    return T


def plane_view(width=32, height=24, depth=0.9, eye=(0.7, 0.0, 1.0), target=(0.7, 0.0, 0.0), seed=0) -> CameraView:
    """A camera looking at a fronto-parallel plane at a fixed optical depth, random colours."""
    rng = np.random.default_rng(seed)
    f = width * 0.9
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    d = np.full((height, width), depth, np.float32)
    return CameraView(rgb, d, K, look_at(eye, target))


def reference_voxelize(views, bounds, grid) -> np.ndarray:
    """Back-project and scatter-mean into the GNFactor 10-channel grid (slow and simple)."""
    b = np.asarray(bounds, float)
    lo, hi = b[:3], b[3:]
    res = (hi - lo) / grid
    pts, cols = [], []
    for v in views:
        h, w = v.depth.shape
        us, vs = np.meshgrid(np.arange(w), np.arange(h))
        z = v.depth.reshape(-1)
        ok = z > 0
        x = (us.reshape(-1) - v.K[0, 2]) / v.K[0, 0] * z
        y = (vs.reshape(-1) - v.K[1, 2]) / v.K[1, 1] * z
        p = np.stack([x, y, z], 1)[ok] @ v.T_base_optical[:3, :3].T + v.T_base_optical[:3, 3]
        pts.append(p)
        cols.append(v.rgb.reshape(-1, 3)[ok] / 127.5 - 1.0)
    p, c = np.concatenate(pts), np.concatenate(cols)
    idx = np.floor((p - lo) / res).astype(int)
    inside = np.all((idx >= 0) & (idx < grid), 1)
    idx, p, c = idx[inside], p[inside], c[inside]
    out = np.zeros((10, grid, grid, grid), np.float32)
    flat = np.ravel_multi_index(idx.T, (grid,) * 3) if len(idx) else np.zeros(0, int)
    cnt = np.bincount(flat, minlength=grid ** 3).astype(np.float64)
    occ = cnt > 0
    for ch, vals in enumerate(np.concatenate([c, p], 1).T):
        s = np.bincount(flat, weights=vals, minlength=grid ** 3)
        out[ch].reshape(-1)[occ] = (s[occ] / cnt[occ])
    ii = np.stack(np.meshgrid(*[np.arange(grid)] * 3, indexing="ij")) / grid
    out[6:9] = ii
    out[9].reshape(-1)[occ] = 1.0
    return out


def synthetic_episode(n=30, seed=0, instruction="pick up the red block", mark=None) -> Episode:
    """Arm moves, stops at frame 10, closes the gripper at 15, moves, stops at 24, ends at n-1."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        moving = not (9 <= i <= 11 or 22 <= i <= 25)
        vel = rng.uniform(0.3, 0.6, 6) if moving else np.zeros(6)
        grip = 0.0 if i < 15 else 0.85
        pos = np.array([0.5 + 0.01 * i, 0.0, 0.3])
        quat = Rotation.from_euler("xyz", [180.0, 0.0, 3.0 * i], degrees=True).as_quat()
        frames.append(Frame(joint_positions=np.zeros(6), joint_velocities=vel, gripper_joint=grip,
                            finger_positions=np.array([grip, grip]), tcp_position=pos, tcp_quaternion=quat,
                            views=[plane_view(seed=seed * 100 + i)],
                            keyframe_mark=bool(mark is not None and i in mark)))
    return Episode(instruction=instruction, frames=frames, name=f"synthetic_{seed}")
