"""RGB-D frames to GNFactor's voxel observation (no ROS): the function training and the node share.

Frames and units: every point, bound and mean is in metres in `link_base`; depth is the
optical-frame z in metres; K is the 3x3 pinhole matrix of the colour optical frame (pixels);
`T_base_optical` maps optical-frame points to link_base.

Cell convention (docs/interfaces.md, "Perception"):
    res = (max - min) / grid_size per axis, cell coordinates u = (p - min) / res,
    a point is inside iff 0 <= u < grid_size on x, y and z (half-open [min, max)),
    and its cell is (i, j, k) = floor(u): i goes with x, j with y, k with z.
    The linear index of cell (i, j, k) is (i * N + j) * N + k (C order of an [X, Y, Z] array).
For depth images, whether a pixel makes a point is decided exactly (a cached per-pixel
interval of float32 depths whose back-projected point lies in [min, max) and in the depth
range); its cell is floor(u) of the float32 u = depth * (R ray / res) + (t - min) / res, so a
point within float32 rounding (about 1e-7 relative) of an inner cell face may land in either
neighbour. `voxelize_points` uses exact float64 comparisons and floor.

The dense observation, float32 [10, X, Y, Z] in GNFactor's channel order:
    0-2 mean RGB scaled to [-1, 1], 3-5 mean xyz (m), 6-8 (i, j, k) / grid_size, 9 occupancy;
    empty cells are zero except the index channels.

API:
    spec = VoxelGridSpec(bounds=(xmin, ymin, zmin, xmax, ymax, zmax), grid_size=100)
    frame = CameraFrame(rgb=uint8 HxWx3, depth=float32 HxW metres, K=3x3, T_base_optical=4x4)
    dense = dense_voxels([frame, ...], spec)            # training: float32 [10, X, Y, Z]
    sparse = voxelize([frame, ...], spec)               # occupied cells only (per-thread cache)
    dense = sparse_to_dense(sparse, spec)               # the same array as dense_voxels
    Voxelizer(spec).voxelize(frames)                    # the node: caches rays and scratch
    DenseGrid(spec).update(sparse)                      # the policy: one reused dense buffer
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Sequence

import numpy as np

NUM_CHANNELS = 10
# The largest grid whose linear cell index fits int32 (and whose i, j, k fit uint16 in the cloud).
MAX_GRID_SIZE = 1024
DEFAULT_MIN_DEPTH = 0.1
DEFAULT_MAX_DEPTH = 3.0
# Colour sums are packed three to one float64 for a single bincount: 17 bits per channel hold
# the sum of up to 514 points of 255 (514 * 255 < 2**17); denser cells take the plain path.
_PACK_BITS = 17
_PACK_MAX_COUNT = (1 << _PACK_BITS) // 255
_RAY_CACHE_SIZE = 8
# Cached camera geometry is also bounded in bytes (22 B per pixel each): a stream of changing
# intrinsics cannot hold more than this (the newest camera is always kept).
_RAY_CACHE_BYTES = 256 << 20


@dataclass(frozen=True)
class VoxelGridSpec:
    """The scene box and grid: bounds (xmin, ymin, zmin, xmax, ymax, zmax) in metres in link_base.

    `grid_size` cells per axis (100 in GNFactor). A policy checkpoint records both and refuses
    observations made with other values.
    """

    bounds: tuple[float, float, float, float, float, float]
    grid_size: int = 100

    def __post_init__(self) -> None:
        try:
            b = tuple(float(v) for v in self.bounds)
        except (TypeError, ValueError):
            b = ()
        if len(b) != 6 or not all(math.isfinite(v) for v in b):
            raise ValueError(
                'scene bounds must be 6 finite numbers [xmin, ymin, zmin, xmax, ymax, '
                f'zmax] (metres), got {self.bounds!r}'
            )
        for axis, name in enumerate('xyz'):
            if not b[axis] < b[axis + 3]:
                raise ValueError(
                    f'scene bounds: {name}min ({b[axis]}) must be below {name}max ({b[axis + 3]})'
                )
        n = self.grid_size
        if (
            isinstance(n, bool)
            or not isinstance(n, (int, np.integer))
            or not 1 <= n <= MAX_GRID_SIZE
        ):
            raise ValueError(f'grid_size must be an integer in [1, {MAX_GRID_SIZE}], got {n!r}')
        object.__setattr__(self, 'bounds', b)
        object.__setattr__(self, 'grid_size', int(n))

    @property
    def lower(self) -> np.ndarray:
        """(xmin, ymin, zmin) in metres, float64."""
        return np.array(self.bounds[:3])

    @property
    def upper(self) -> np.ndarray:
        """(xmax, ymax, zmax) in metres, float64 (outside the grid: half-open)."""
        return np.array(self.bounds[3:])

    @property
    def resolution(self) -> np.ndarray:
        """Cell edge per axis in metres, float64: (max - min) / grid_size."""
        return (self.upper - self.lower) / self.grid_size

    @property
    def num_cells(self) -> int:
        """grid_size ** 3."""
        return self.grid_size**3

    @property
    def shape(self) -> tuple[int, int, int]:
        """(X, Y, Z) cells."""
        return (self.grid_size,) * 3

    def cell_indices(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cells of points (P, 3) in metres, link_base: (ijk int64 (P, 3), inside bool (P,)).

        Inside means min <= p < max on every axis (exact float64 comparisons); NaN is outside.
        ijk is floor((p - min) / res) clamped to [0, grid_size - 1] (a point a rounding error
        below max lands in the last cell); rows that are not inside hold 0.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = np.all((p >= self.lower) & (p < self.upper), axis=1)
        with np.errstate(invalid='ignore'):
            u = np.where(inside[:, None], (p - self.lower) / self.resolution, 0.0)
        ijk = np.clip(np.floor(u), 0, self.grid_size - 1).astype(np.int64)
        return ijk, inside

    def linear_index(self, ijk: np.ndarray) -> np.ndarray:
        """Linear cell index (i * N + j) * N + k of cells ijk (P, 3), int64."""
        ijk = np.asarray(ijk, dtype=np.int64).reshape(-1, 3)
        n = self.grid_size
        return (ijk[:, 0] * n + ijk[:, 1]) * n + ijk[:, 2]

    def unravel_index(self, linear: np.ndarray) -> np.ndarray:
        """Cells (P, 3) int64 of linear indices (the inverse of linear_index)."""
        linear = np.asarray(linear, dtype=np.int64).reshape(-1)
        return np.stack(np.unravel_index(linear, self.shape), axis=1)

    def cell_centres(self, ijk: np.ndarray) -> np.ndarray:
        """Centres (P, 3) in metres, link_base, of cells ijk (P, 3): min + res * (ijk + 0.5)."""
        return self.lower + self.resolution * (np.asarray(ijk, dtype=np.float64) + 0.5)


@dataclass(frozen=True)
class CameraFrame:
    """One registered RGB-D view: the unit both the node and training voxelize.

    rgb: uint8 (H, W, 3); depth: float32 (H, W) optical-frame z in metres (0, NaN, inf = none);
    K: 3x3 intrinsics of the colour optical frame (pixels); T_base_optical: 4x4 pose of the
    colour optical frame in link_base (metres). `name` only labels error messages.
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_base_optical: np.ndarray
    name: str = 'camera'

    def __post_init__(self) -> None:
        rgb = np.ascontiguousarray(self.rgb)
        depth = np.ascontiguousarray(self.depth, dtype=np.float32)
        K = np.asarray(self.K, dtype=np.float64)
        T = np.asarray(self.T_base_optical, dtype=np.float64)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(
                f'{self.name}: rgb must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}'
            )
        if depth.shape != rgb.shape[:2]:
            raise ValueError(
                f'{self.name}: depth is {depth.shape[1]}x{depth.shape[0]} but rgb is '
                f'{rgb.shape[1]}x{rgb.shape[0]} (they must be registered, same size)'
            )
        validate_intrinsics(K, self.name)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)) or T[3].tolist() != [0.0, 0.0, 0.0, 1.0]:
            raise ValueError(f'{self.name}: T_base_optical must be a finite 4x4 rigid transform')
        object.__setattr__(self, 'rgb', rgb)
        object.__setattr__(self, 'depth', depth)
        object.__setattr__(self, 'K', K)
        object.__setattr__(self, 'T_base_optical', T)


@dataclass(frozen=True)
class SparseVoxels:
    """The occupied cells of one observation, sorted by linear index (no duplicates).

    indices (M,) int64 linear cell index; counts (M,) int64 points averaged; rgb (M, 3) float32
    mean colour in [-1, 1]; xyz (M, 3) float32 mean position in metres, link_base.
    """

    indices: np.ndarray
    counts: np.ndarray
    rgb: np.ndarray
    xyz: np.ndarray

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    @staticmethod
    def empty() -> 'SparseVoxels':
        """No occupied cell."""
        return SparseVoxels(
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, 3), np.float32),
            np.zeros((0, 3), np.float32),
        )


def validate_intrinsics(K: np.ndarray, what: str = 'camera') -> None:
    """Raise ValueError unless K is a finite 3x3 pinhole matrix with positive focal lengths."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f'{what}: K must be a finite 3x3 matrix')
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
        raise ValueError(
            f'{what}: focal length fx={K[0, 0]}, fy={K[1, 1]} must be positive '
            f'(a zero K means an uncalibrated camera)'
        )
    if K[2].tolist() != [0.0, 0.0, 1.0] or K[1, 0] != 0.0:
        raise ValueError(
            f'{what}: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}'
        )


def pixel_rays(K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Optical-frame rays (3, H*W) float64 with z = 1 through each pixel centre, row-major.

    Pixel (u, v) = (column, row) is the centre of that pixel (the OpenCV / ROS convention), so a
    point at depth d is d * ray in the optical frame (x right, y down, z forward, metres).
    """
    K = np.asarray(K, dtype=np.float64)
    fx, skew, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    # K is upper triangular (validate_intrinsics): invert it by back substitution.
    y = (np.arange(height, dtype=np.float64) - cy) / fy
    x = (np.arange(width, dtype=np.float64)[None, :] - cx - skew * y[:, None]) / fx
    rays = np.ones((3, height, width))
    rays[0] = x
    rays[1] = y[:, None]
    return rays.reshape(3, -1)


def backproject_depth(
    depth: np.ndarray, K: np.ndarray, T_base_optical: np.ndarray | None = None
) -> np.ndarray:
    """Points (H*W, 3) float64 in metres of a depth image (metres), row-major pixel order.

    In the optical frame, or in link_base when T_base_optical is given. Invalid depth
    (0, NaN, inf) gives the corresponding (0 / NaN / inf) rows: filter them yourself.
    """
    depth = np.asarray(depth, dtype=np.float64)
    points = (pixel_rays(K, *depth.shape) * depth.reshape(1, -1)).T
    if T_base_optical is None:
        return points
    T = np.asarray(T_base_optical, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def _finish(
    linear: np.ndarray, u: np.ndarray, colours: np.ndarray, spec: VoxelGridSpec, slot: np.ndarray
) -> SparseVoxels:
    """Average points per cell: linear int32 (P,), cell coordinates u (3, P), colours (P, 3) uint8.

    `slot` (int32, N^3) is scratch the caller keeps between calls (any content).
    """
    if linear.size == 0:
        return SparseVoxels.empty()
    # Occupied cells and their counts from the sorted indices (numpy's SIMD sort beats both
    # np.unique and scanning a mark array over the grid), then each point's cell number
    # through a grid-sized lookup, for the per-cell sums.
    ordered = np.sort(linear)
    first = np.empty(ordered.size, bool)
    first[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    cells = ordered[starts]
    counts = np.diff(starts, append=ordered.size)
    m = cells.size
    slot[cells] = np.arange(m, dtype=np.int32)
    cell_of_point = slot[linear]
    mean_u = np.stack([np.bincount(cell_of_point, weights=c, minlength=m) for c in u], axis=1)
    mean_u /= counts[:, None]
    xyz = (spec.lower + spec.resolution * mean_u).astype(np.float32)
    rgb_sum = _colour_sums(cell_of_point, colours, counts)
    rgb = (rgb_sum / counts[:, None] / 127.5 - 1.0).astype(np.float32)
    return SparseVoxels(cells.astype(np.int64), counts.astype(np.int64), rgb, xyz)


def _colour_sums(cell_of_point: np.ndarray, colours: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per-cell sums (M, 3) float64 of uint8 colours (P, 3) (exact integers)."""
    m = counts.size
    if counts.max() > _PACK_MAX_COUNT:
        return np.stack(
            [np.bincount(cell_of_point, weights=colours[:, c], minlength=m) for c in range(3)],
            axis=1,
        )
    # One bincount instead of three: r * 2^34 + g * 2^17 + b stays an exact float64 integer
    # (exact integers below 2^53, so the matrix product is exact too).
    packed = colours @ np.array([2.0 ** (2 * _PACK_BITS), 2.0**_PACK_BITS, 1.0])
    total = np.bincount(cell_of_point, weights=packed, minlength=m).astype(np.int64)
    mask = (1 << _PACK_BITS) - 1
    return np.stack(
        [total >> (2 * _PACK_BITS), (total >> _PACK_BITS) & mask, total & mask], axis=1
    ).astype(np.float64)


def _float32_at_least(x: np.ndarray, strict: np.ndarray) -> np.ndarray:
    """Return the smallest float32 >= x (> x where strict), elementwise, from float64 x."""
    f = x.astype(np.float32)
    below = np.where(strict, f <= x, f < x)
    return np.where(below, np.nextafter(f, np.float32(np.inf)), f)


def _float32_at_most(x: np.ndarray, strict: np.ndarray) -> np.ndarray:
    """Return the largest float32 <= x (< x where strict), elementwise, from float64 x."""
    f = x.astype(np.float32)
    above = np.where(strict, f >= x, f > x)
    return np.where(above, np.nextafter(f, np.float32(-np.inf)), f)


class _CameraGeometry:
    """Per camera (K, T, image size, depth range): what makes a depth image cheap to voxelize.

    lo, hi: per pixel, the float32 depths whose point lies in the grid and the depth range,
    lo <= d <= hi (the grid's half-open faces and the closed depth range turned into exact
    float32 bounds); scale, offset: cell coordinates u = d * scale + offset (float32).
    """

    def __init__(
        self,
        K: np.ndarray,
        T: np.ndarray,
        height: int,
        width: int,
        spec: VoxelGridSpec,
        min_depth: float,
        max_depth: float,
    ) -> None:
        res = spec.resolution
        rays = T[:3, :3] @ pixel_rays(K, height, width)  # link_base rays, optical z = 1
        self.scale = (rays / res[:, None]).astype(np.float32)
        self.offset = ((T[:3, 3] - spec.lower) / res).astype(np.float32)
        n = height * width
        # Point p = t + d * r per axis: min <= p < max bounds d from below and above, which
        # way round depends on the sign of r (a bound from max is strict); r = 0 is all or
        # nothing. Bounds are combined in float64 and rounded to float32 once, inwards.
        lower, lower_strict = np.full(n, float(min_depth)), np.zeros(n, bool)
        upper, upper_strict = np.full(n, float(max_depth)), np.zeros(n, bool)
        for axis in range(3):
            r, t = rays[axis], T[axis, 3]
            with np.errstate(divide='ignore', invalid='ignore'):
                at_min = (spec.lower[axis] - t) / r
                at_max = (spec.upper[axis] - t) / r
            up = r > 0
            flat = r == 0
            low, high = np.where(up, at_min, at_max), np.where(up, at_max, at_min)
            if spec.lower[axis] <= t < spec.upper[axis]:
                low[flat], high[flat] = -np.inf, np.inf
            else:
                low[flat], high[flat] = np.inf, -np.inf
            _tighten(lower, lower_strict, low, ~up & ~flat, np.greater)
            _tighten(upper, upper_strict, high, up, np.less)
        self.lo = _float32_at_least(lower, lower_strict)
        self.hi = _float32_at_most(upper, upper_strict)
        self.inside = np.empty(n, bool)
        self.test = np.empty(n, bool)

    @property
    def nbytes(self) -> int:
        return self.scale.nbytes + self.lo.nbytes + self.hi.nbytes + 2 * self.inside.nbytes


def _tighten(
    bound: np.ndarray, strict: np.ndarray, new: np.ndarray, new_strict: np.ndarray, tighter
) -> None:
    """Set bound to the tighter of bound and new, in place; a tie is strict if either one is."""
    strict |= (new == bound) & new_strict
    take = tighter(new, bound)
    bound[take] = new[take]
    strict[take] = new_strict[take]


class Voxelizer:
    """Frames to SparseVoxels, keeping per-camera rays and scratch between calls (not thread-safe).

    min_depth / max_depth (metres, optical z): depth outside [min_depth, max_depth] makes no
    point; so do 0, NaN and inf. Memory held: 4 bytes per grid cell of scratch (4 MB for
    100^3) plus 22 bytes per pixel per cached camera (6.8 MB for 640x480); the dense grid is
    never allocated.
    """

    def __init__(
        self,
        spec: VoxelGridSpec,
        min_depth: float = DEFAULT_MIN_DEPTH,
        max_depth: float = DEFAULT_MAX_DEPTH,
    ) -> None:
        if not (
            math.isfinite(min_depth) and math.isfinite(max_depth) and 0.0 < min_depth <= max_depth
        ):
            raise ValueError(
                f'depth range must satisfy 0 < min_depth <= max_depth (finite m), '
                f'got [{min_depth}, {max_depth}]'
            )
        self.spec = spec
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self._slot = np.zeros(spec.num_cells, np.int32)
        self._geometry: dict[tuple, _CameraGeometry] = {}

    @property
    def nbytes(self) -> int:
        """Bytes held between calls (scratch and cached camera geometry)."""
        return self._slot.nbytes + sum(g.nbytes for g in self._geometry.values())

    def _camera(self, frame: CameraFrame) -> _CameraGeometry:
        h, w = frame.depth.shape
        key = (h, w, frame.K.tobytes(), frame.T_base_optical.tobytes())
        geometry = self._geometry.get(key)
        if geometry is None:
            geometry = _CameraGeometry(
                frame.K, frame.T_base_optical, h, w, self.spec, self.min_depth, self.max_depth
            )
            while self._geometry and (
                len(self._geometry) >= _RAY_CACHE_SIZE
                or sum(g.nbytes for g in self._geometry.values()) + geometry.nbytes
                > _RAY_CACHE_BYTES
            ):
                self._geometry.pop(next(iter(self._geometry)))
            self._geometry[key] = geometry
        return geometry

    def _frame_points(self, frame: CameraFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear cells (P,) int32, cell coordinates (3, P) float32, colours (P, 3) uint8."""
        g = self._camera(frame)
        d = frame.depth.reshape(-1)
        # One interval test per pixel decides inside-ness (NaN fails it, so do 0 and inf).
        inside = np.greater_equal(d, g.lo, out=g.inside)
        inside &= np.less_equal(d, g.hi, out=g.test)
        selected = np.flatnonzero(inside)
        coords = np.take(g.scale, selected, axis=1)
        coords *= np.take(d, selected)
        coords += g.offset[:, None]
        n = self.spec.grid_size
        # Truncation is floor here (u > -1 even with rounding); the minimum keeps a point a
        # rounding error below max in the last cell.
        ijk = coords.astype(np.int32)
        np.minimum(ijk, n - 1, out=ijk)
        linear = ijk[0] * np.int32(n * n)
        linear += ijk[1] * np.int32(n)
        linear += ijk[2]
        colours = np.take(frame.rgb.reshape(-1, 3), selected, axis=0)
        return linear, coords, colours

    def voxelize(self, frames: Sequence[CameraFrame]) -> SparseVoxels:
        """Fuse the frames' points (link_base) into per-cell means; cells sorted by linear index."""
        if isinstance(frames, CameraFrame):
            frames = [frames]
        parts = [self._frame_points(f) for f in frames]
        if not parts:
            return SparseVoxels.empty()
        if len(parts) == 1:
            linear, u, colours = parts[0]
        else:
            linear = np.concatenate([p[0] for p in parts])
            u = np.concatenate([p[1] for p in parts], axis=1)
            colours = np.concatenate([p[2] for p in parts])
        return _finish(linear, u, colours, self.spec, self._slot)

    def voxelize_points(self, points: np.ndarray, colours: np.ndarray) -> SparseVoxels:
        """Per-cell means of points (P, 3) metres link_base with colours (P, 3) uint8.

        Points outside [min, max) (VoxelGridSpec.cell_indices) are dropped; there is no depth
        range here (the points have no camera).
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        colours = np.asarray(colours)
        if colours.dtype != np.uint8 or colours.shape != points.shape:
            raise ValueError(
                f'colours must be uint8 (P, 3) like points {points.shape}, got '
                f'{colours.dtype} {colours.shape}'
            )
        ijk, inside = self.spec.cell_indices(points)
        linear = self.spec.linear_index(ijk[inside]).astype(np.int32)
        u = (points[inside] - self.spec.lower) / self.spec.resolution
        return _finish(linear, u.T, colours[inside], self.spec, self._slot)


_local = threading.local()
_SHARED_VOXELIZERS = 4


def _shared_voxelizer(spec: VoxelGridSpec, min_depth: float, max_depth: float) -> Voxelizer:
    """Return this thread's Voxelizer for (spec, depth range): repeated calls reuse camera rays."""
    cache = _local.__dict__.setdefault('voxelizers', {})
    key = (spec, float(min_depth), float(max_depth))
    voxelizer = cache.get(key)
    if voxelizer is None:
        if len(cache) >= _SHARED_VOXELIZERS:
            cache.pop(next(iter(cache)))
        voxelizer = cache[key] = Voxelizer(spec, min_depth, max_depth)
    return voxelizer


def voxelize(
    frames: Sequence[CameraFrame],
    spec: VoxelGridSpec,
    min_depth: float = DEFAULT_MIN_DEPTH,
    max_depth: float = DEFAULT_MAX_DEPTH,
) -> SparseVoxels:
    """Occupied cells of the fused frames (see the module docstring for the convention).

    Uses a per-thread cached Voxelizer: a camera pose seen before costs no ray set-up (a new
    640x480 pose costs about 30 ms once).
    """
    return _shared_voxelizer(spec, min_depth, max_depth).voxelize(frames)


def _index_channel_values(spec: VoxelGridSpec) -> np.ndarray:
    """(i / N for i in 0..N-1) as float32: the value of index channels 6, 7, 8."""
    return np.arange(spec.grid_size, dtype=np.float32) / np.float32(spec.grid_size)


def sparse_to_dense(sparse: SparseVoxels, spec: VoxelGridSpec) -> np.ndarray:
    """Return the dense observation float32 [10, X, Y, Z] (GNFactor channel order) of the cells.

    A fresh 40 MB array per call (for 100^3); a node converting every frame should keep a
    `DenseGrid`, which rewrites only the cells that changed.
    """
    n = spec.grid_size
    out = np.zeros((NUM_CHANNELS, n, n, n), np.float32)
    index = _index_channel_values(spec)
    out[6] = index[:, None, None]
    out[7] = index[None, :, None]
    out[8] = index[None, None, :]
    _scatter(out, sparse, spec)
    return out


def _scatter(out: np.ndarray, sparse: SparseVoxels, spec: VoxelGridSpec) -> None:
    """Write the occupied cells' channels 0-5 and 9 into a dense [10, N, N, N] array."""
    if not len(sparse):
        return
    if sparse.indices.min() < 0 or sparse.indices.max() >= spec.num_cells:
        raise ValueError(f'sparse voxels hold cell indices outside a {spec.grid_size}^3 grid')
    flat = out.reshape(NUM_CHANNELS, -1)
    for c in range(3):  # row by row: numpy's fast 1-D scatter path
        flat[c, sparse.indices] = sparse.rgb[:, c]
        flat[3 + c, sparse.indices] = sparse.xyz[:, c]
    flat[9, sparse.indices] = 1.0


class DenseGrid:
    """A reused dense observation buffer, updated in O(occupied cells) per frame.

    `update(sparse)` returns `self.array`, equal to `sparse_to_dense(sparse, spec)`; the same
    array is overwritten by the next update, so copy it to keep it (and do not write to it).
    The index channels are written once; each update clears the cells the previous one set.
    """

    def __init__(self, spec: VoxelGridSpec) -> None:
        self.spec = spec
        self.array = sparse_to_dense(SparseVoxels.empty(), spec)
        self._filled = np.zeros(0, np.int64)

    def update(self, sparse: SparseVoxels) -> np.ndarray:
        """Return the dense observation of `sparse` (float32 [10, X, Y, Z], shared buffer)."""
        flat = self.array.reshape(NUM_CHANNELS, -1)
        for c in (0, 1, 2, 3, 4, 5, 9):
            flat[c, self._filled] = 0.0
        self._filled = np.zeros(0, np.int64)  # consistent even if _scatter raises
        _scatter(self.array, sparse, self.spec)
        self._filled = sparse.indices.copy()
        return self.array


def dense_voxels(
    frames: Sequence[CameraFrame],
    spec: VoxelGridSpec,
    min_depth: float = DEFAULT_MIN_DEPTH,
    max_depth: float = DEFAULT_MAX_DEPTH,
) -> np.ndarray:
    """Training's entry point: frames to the float32 [10, X, Y, Z] observation the policy sees."""
    return sparse_to_dense(voxelize(frames, spec, min_depth, max_depth), spec)
