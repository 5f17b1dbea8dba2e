"""Keyframe action encoding: discretised targets for training and decoding back to a pose.

Frames and units: positions in metres in ``link_base``, quaternions x, y, z, w (scipy order),
angles in degrees for the Euler bins (scipy extrinsic 'xyz'). The same functions, inverted, make
the training targets, so decoding the encoded target gives back the cell centre and bin angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Keyframe:
    """A decoded keyframe: ``link_tcp`` target in ``link_base`` plus the gripper flags."""

    position: np.ndarray  # (3,) metres, link_base
    quaternion: np.ndarray  # (4,) xyzw, w >= 0
    gripper_open: bool
    ignore_collisions: bool


def _bounds(bounds: Sequence[float]) -> tuple:
    b = np.asarray(bounds, dtype=np.float64)
    return b[:3], b[3:]


def position_to_index(position: np.ndarray, bounds: Sequence[float], grid_size: int) -> np.ndarray:
    """Cell index (i, j, k) of positions (..., 3) in metres; floor((p - min)/res), clamped.

    i goes with x, j with y, k with z; a position outside the bounds is clamped to the border cell.
    """
    lo, hi = _bounds(bounds)
    res = (hi - lo) / grid_size
    idx = np.floor((np.asarray(position, dtype=np.float64) - lo) / res).astype(np.int64)
    return np.clip(idx, 0, grid_size - 1)


def index_to_position(index: np.ndarray, bounds: Sequence[float], grid_size: int) -> np.ndarray:
    """Centre (metres, link_base) of cells (..., 3): min + res * (idx + 0.5)."""
    lo, hi = _bounds(bounds)
    res = (hi - lo) / grid_size
    return lo + res * (np.asarray(index, dtype=np.float64) + 0.5)


def refine_position(
    probs: np.ndarray, index: np.ndarray, radius: int, bounds: Sequence[float]
) -> np.ndarray:
    """Return the sub-cell translation (metres, link_base) around the argmax cell ``index``.

    It is the probability-weighted mean of the cell centres within ``radius`` cells (per axis,
    clipped at the grid's faces) of ``index``.

    ``probs`` is the (G, G, G) softmax of the translation logits and ``index`` its argmax cell.
    The model is trained on one-hot cells of continuous positions (under continuous SE(3)
    shifts), so the probability a target near a cell face puts on the neighbour says where in
    the cell it lies. ``radius`` 0 gives the argmax cell's centre. The result stays inside the
    window's cells, so inside the scene bounds.
    """
    if radius < 0:
        raise ValueError(f'refinement radius must be >= 0 cells, got {radius}')
    grid_size = probs.shape[0]
    centre = np.asarray(index, dtype=np.int64)
    if radius == 0:
        return index_to_position(centre, bounds, grid_size)
    lo = np.maximum(centre - radius, 0)
    hi = np.minimum(centre + radius + 1, grid_size)
    w = np.asarray(probs[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]], dtype=np.float64)
    total = w.sum()
    if not np.isfinite(total) or total <= 0:
        return index_to_position(centre, bounds, grid_size)
    mean = [
        float(
            (
                w.sum(axis=tuple(a for a in range(3) if a != axis)) * np.arange(lo[axis], hi[axis])
            ).sum()
            / total
        )
        for axis in range(3)
    ]
    return index_to_position(np.array(mean), bounds, grid_size)


def flat_index(index: np.ndarray, grid_size: int) -> np.ndarray:
    """Flatten (..., 3) cell indices in the [X, Y, Z] (C-order) layout of the logits volume."""
    index = np.asarray(index, dtype=np.int64)
    return (index[..., 0] * grid_size + index[..., 1]) * grid_size + index[..., 2]


def unflatten_index(flat: np.ndarray, grid_size: int) -> np.ndarray:
    """Inverse of :func:`flat_index`: (...,) -> (..., 3)."""
    flat = np.asarray(flat, dtype=np.int64)
    return np.stack(np.unravel_index(flat, (grid_size,) * 3), axis=-1)


def normalize_quaternion(quaternion: np.ndarray) -> np.ndarray:
    """Return the unit quaternion (xyzw) with w >= 0 (q and -q are the same rotation).

    Raises ValueError for a zero or non-finite quaternion.
    """
    q = np.asarray(quaternion, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < 1e-12):
        raise ValueError(f'quaternion must be finite and non-zero, got {quaternion}')
    q = q / n
    return np.where(q[..., 3:4] < 0, -q, q)


def quaternion_to_bins(quaternion: np.ndarray, resolution_deg: float = 5.0) -> np.ndarray:
    """Euler 'xyz' (extrinsic, degrees) bins of quaternions (..., 4) -> (..., 3) ints.

    bin = round((angle + 180) / resolution) mod bins, so +180 and -180 degrees share bin 0.
    """
    q = normalize_quaternion(quaternion)
    euler = (
        Rotation.from_quat(q.reshape(-1, 4))
        .as_euler('xyz', degrees=True)
        .reshape(q.shape[:-1] + (3,))
    )
    bins = int(round(360.0 / resolution_deg))
    return np.mod(np.round((euler + 180.0) / resolution_deg).astype(np.int64), bins)


def bins_to_quaternion(bins: np.ndarray, resolution_deg: float = 5.0) -> np.ndarray:
    """Quaternion (xyzw, w >= 0) of Euler 'xyz' bins (..., 3): angle = bin*res - 180 degrees."""
    b = np.asarray(bins, dtype=np.float64)
    euler = b * resolution_deg - 180.0
    q = (
        Rotation.from_euler('xyz', euler.reshape(-1, 3), degrees=True)
        .as_quat()
        .reshape(b.shape[:-1] + (4,))
    )
    return normalize_quaternion(q)


def time_feature(keyframe_index: int, episode_length: int) -> float:
    """Proprio time feature (1 - k/(L-1))*2 - 1: +1 at the first keyframe, -1 at k >= L-1."""
    k = min(max(int(keyframe_index), 0), episode_length - 1)
    return (1.0 - k / float(episode_length - 1)) * 2.0 - 1.0


def proprio_vector(
    gripper_open: bool,
    finger_positions: Sequence[float],
    keyframe_index: int,
    episode_length: int,
    finger_range: Sequence[float] = (0.0, 0.85),
) -> np.ndarray:
    """Proprioception [gripper_open, finger_a, finger_b, time] as float32 (4,).

    Finger positions are in the data's units (drive_joint radians for the xArm gripper), clipped
    to ``finger_range``.
    """
    f = np.clip(
        np.asarray(finger_positions, dtype=np.float64).reshape(2), finger_range[0], finger_range[1]
    )
    return np.array(
        [float(bool(gripper_open)), f[0], f[1], time_feature(keyframe_index, episode_length)],
        dtype=np.float32,
    )


@dataclass(frozen=True)
class ActionTarget:
    """Discretised training target for one keyframe."""

    trans_index: np.ndarray  # (3,) int64 cell (i, j, k)
    rot_bins: np.ndarray  # (3,) int64 Euler xyz bins
    gripper_open: int
    ignore_collisions: int


def encode_keyframe(
    position: np.ndarray,
    quaternion: np.ndarray,
    gripper_open: bool,
    ignore_collisions: bool,
    bounds: Sequence[float],
    grid_size: int,
    resolution_deg: float = 5.0,
) -> ActionTarget:
    """Keyframe pose (metres, link_base; quaternion xyzw) -> discretised target."""
    return ActionTarget(
        trans_index=position_to_index(position, bounds, grid_size),
        rot_bins=quaternion_to_bins(quaternion, resolution_deg),
        gripper_open=int(bool(gripper_open)),
        ignore_collisions=int(bool(ignore_collisions)),
    )


def decode_keyframe(
    target: ActionTarget, bounds: Sequence[float], grid_size: int, resolution_deg: float = 5.0
) -> Keyframe:
    """Discretised target (or argmax of the heads) -> keyframe pose in link_base."""
    return Keyframe(
        position=index_to_position(target.trans_index, bounds, grid_size),
        quaternion=bins_to_quaternion(target.rot_bins, resolution_deg),
        gripper_open=bool(target.gripper_open),
        ignore_collisions=bool(target.ignore_collisions),
    )
