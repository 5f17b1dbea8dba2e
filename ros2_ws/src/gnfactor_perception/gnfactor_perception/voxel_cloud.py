"""The /gnfactor/voxels PointCloud2 layout: SparseVoxels <-> point bytes (no ROS imports).

One point per occupied cell, sorted by linear cell index, little endian, point_step 40:

    offset  name    type     meaning
    0       x       float32  mean x of the cell's points (metres, link_base) = dense channel 3
    4       y       float32  mean y = channel 4
    8       z       float32  mean z = channel 5
    12      rgb     float32  PCL packed colour: uint32 0x00RRGGBB reinterpreted as float32
    16      mean_r  float32  mean red scaled to [-1, 1] = dense channel 0
    20      mean_g  float32  channel 1
    24      mean_b  float32  channel 2
    28      count   uint32   number of points averaged
    32      i       uint16   cell index along x
    34      j       uint16   cell index along y
    36      k       uint16   cell index along z
    (38-39 padding)

Scene bounds and grid size are not in the message (PointCloud2 has no metadata): they are the
voxelizer's parameters, published in its diagnostics; `unpack_voxel_cloud` checks that the
cells' points lie in their cells, which catches a bounds or grid mismatch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gnfactor_perception.voxelization import SparseVoxels, VoxelGridSpec

# sensor_msgs/PointField datatype constants and their numpy types.
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
POINT_FIELD_DTYPES = {
    INT8: 'i1',
    UINT8: 'u1',
    INT16: 'i2',
    UINT16: 'u2',
    INT32: 'i4',
    UINT32: 'u4',
    FLOAT32: 'f4',
    FLOAT64: 'f8',
}


@dataclass(frozen=True)
class CloudField:
    """One PointCloud2 field: name, byte offset, PointField datatype, count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


VOXEL_CLOUD_FIELDS = (
    CloudField('x', 0, FLOAT32),
    CloudField('y', 4, FLOAT32),
    CloudField('z', 8, FLOAT32),
    CloudField('rgb', 12, FLOAT32),
    CloudField('mean_r', 16, FLOAT32),
    CloudField('mean_g', 20, FLOAT32),
    CloudField('mean_b', 24, FLOAT32),
    CloudField('count', 28, UINT32),
    CloudField('i', 32, UINT16),
    CloudField('j', 34, UINT16),
    CloudField('k', 36, UINT16),
)
POINT_STEP = 40
# Slack for a mean that float32 rounding put a hair outside its cell (in cell units).
_CELL_TOLERANCE = 1e-3


def _cloud_dtype(fields: Sequence[Any], point_step: int, bigendian: bool = False) -> np.dtype:
    order = '>' if bigendian else '<'
    names, formats, offsets = [], [], []
    for f in fields:
        if int(f.datatype) not in POINT_FIELD_DTYPES:
            raise ValueError(f'field {f.name!r} has unknown PointField datatype {f.datatype}')
        if int(f.count) != 1:
            raise ValueError(f'field {f.name!r} has count {f.count}; only 1 is supported')
        names.append(f.name)
        formats.append(order + POINT_FIELD_DTYPES[int(f.datatype)])
        offsets.append(int(f.offset))
    try:
        return np.dtype(
            {'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': int(point_step)}
        )
    except ValueError as exc:
        raise ValueError(f'fields do not fit point_step {point_step}: {exc}') from None


VOXEL_CLOUD_DTYPE = _cloud_dtype(VOXEL_CLOUD_FIELDS, POINT_STEP)


def packed_rgb(rgb: np.ndarray) -> np.ndarray:
    """PCL's packed colour (M,) float32 (uint32 0x00RRGGBB bits) of colours (M, 3) in [-1, 1]."""
    levels = np.rint((np.asarray(rgb, np.float32) + 1.0) * 127.5)
    levels = np.clip(levels, 0, 255).astype(np.uint32)
    return ((levels[:, 0] << 16) | (levels[:, 1] << 8) | levels[:, 2]).view(np.float32)


def pack_voxel_cloud(sparse: SparseVoxels, spec: VoxelGridSpec) -> np.ndarray:
    """Pack the cloud's points: a structured array (M,) of VOXEL_CLOUD_DTYPE (bytes: .tobytes())."""
    points = np.zeros(len(sparse), VOXEL_CLOUD_DTYPE)
    points['x'] = sparse.xyz[:, 0]
    points['y'] = sparse.xyz[:, 1]
    points['z'] = sparse.xyz[:, 2]
    points['rgb'] = packed_rgb(sparse.rgb)
    points['mean_r'] = sparse.rgb[:, 0]
    points['mean_g'] = sparse.rgb[:, 1]
    points['mean_b'] = sparse.rgb[:, 2]
    points['count'] = sparse.counts
    ijk = spec.unravel_index(sparse.indices)
    points['i'] = ijk[:, 0]
    points['j'] = ijk[:, 1]
    points['k'] = ijk[:, 2]
    return points


def unpack_voxel_cloud(
    data: Any,
    fields: Sequence[Any],
    point_step: int,
    width: int,
    height: int,
    is_bigendian: bool,
    spec: VoxelGridSpec,
) -> SparseVoxels:
    """Unpack SparseVoxels from a /gnfactor/voxels PointCloud2's fields.

    The fields: any objects with .name, .offset, .datatype, .count, e.g. sensor_msgs/PointField.

    Raises ValueError when a field is missing or of another type, the data length is not
    point_step * width * height, a cell index is outside the grid, a cell repeats, a position
    or colour is NaN or infinite, a colour is outside [-1, 1], a count is 0, or the points do
    not lie in their cells (the cloud was made with other bounds or grid size).
    """
    by_name = {f.name: f for f in fields}
    for expected in VOXEL_CLOUD_FIELDS:
        got = by_name.get(expected.name)
        if got is None:
            raise ValueError(f'voxel cloud has no field {expected.name!r}')
        if int(got.datatype) != expected.datatype:
            raise ValueError(
                f'voxel cloud field {expected.name!r} has datatype {got.datatype}, '
                f'expected {expected.datatype}'
            )
    wanted = [by_name[f.name] for f in VOXEL_CLOUD_FIELDS]
    dtype = _cloud_dtype(wanted, point_step, bool(is_bigendian))
    n = int(width) * int(height)
    buffer = np.frombuffer(data, dtype=np.uint8)
    if buffer.size != n * int(point_step):
        raise ValueError(
            f'voxel cloud data has {buffer.size} bytes, expected point_step * width * '
            f'height = {point_step} * {width} * {height}'
        )
    points = np.frombuffer(buffer, dtype=dtype, count=n)
    ijk = np.stack([points['i'], points['j'], points['k']], axis=1).astype(np.int64)
    if n and ijk.max() >= spec.grid_size:
        raise ValueError(
            f'voxel cloud has cell index {int(ijk.max())}, outside a grid of '
            f'{spec.grid_size} (grid_size mismatch)'
        )
    indices = spec.linear_index(ijk)
    order = np.argsort(indices, kind='stable')
    indices = indices[order]
    if np.any(indices[1:] == indices[:-1]):
        raise ValueError('voxel cloud repeats a cell')
    points = points[order]
    xyz = np.stack([points['x'], points['y'], points['z']], axis=1).astype(np.float32)
    rgb = np.stack([points['mean_r'], points['mean_g'], points['mean_b']], axis=1).astype(
        np.float32
    )
    bad = ~np.all(np.isfinite(xyz), axis=1)
    if np.any(bad):
        raise ValueError(
            f'voxel cloud has {int(bad.sum())} points with a NaN or infinite x, y or z'
        )
    bad = ~np.all(np.isfinite(rgb) & (np.abs(rgb) <= 1.0 + _CELL_TOLERANCE), axis=1)
    if np.any(bad):
        raise ValueError(
            f'voxel cloud has {int(bad.sum())} points whose mean_r, mean_g, mean_b are not '
            f'finite values in [-1, 1]'
        )
    if n and int(points['count'].min()) < 1:
        raise ValueError(
            'voxel cloud has a cell with count 0 (every cell averages at least one point)'
        )
    u = (xyz.astype(np.float64) - spec.lower) / spec.resolution - ijk[order]
    if n and not np.all((u > -_CELL_TOLERANCE) & (u < 1.0 + _CELL_TOLERANCE)):
        raise ValueError(
            'voxel cloud points do not lie in their cells: it was made with other '
            'scene_bounds or grid_size than these'
        )
    return SparseVoxels(indices, points['count'].astype(np.int64), rgb, xyz)


def sparse_from_cloud(msg: Any, spec: VoxelGridSpec) -> SparseVoxels:
    """`unpack_voxel_cloud` of a sensor_msgs/PointCloud2-like message (duck-typed, no ROS)."""
    return unpack_voxel_cloud(
        msg.data, msg.fields, msg.point_step, msg.width, msg.height, msg.is_bigendian, spec
    )
