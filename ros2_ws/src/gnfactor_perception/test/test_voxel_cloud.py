"""The /gnfactor/voxels point layout: exact dense reconstruction and checked unpacking."""

from dataclasses import replace

import numpy as np
import pytest

from gnfactor_perception.synthetic import camera_frame_of, look_at, pinhole, table_top_scene
from gnfactor_perception.voxel_cloud import (
    FLOAT32,
    POINT_STEP,
    UINT16,
    UINT32,
    VOXEL_CLOUD_DTYPE,
    VOXEL_CLOUD_FIELDS,
    CloudField,
    pack_voxel_cloud,
    packed_rgb,
    unpack_voxel_cloud,
)
from gnfactor_perception.voxelization import (
    SparseVoxels,
    VoxelGridSpec,
    dense_voxels,
    sparse_to_dense,
    voxelize,
)

SPEC = VoxelGridSpec((0.2, -0.5, 0.0, 1.2, 0.5, 1.0), 100)


@pytest.fixture(scope='module')
def frames():
    K = pinhole(96, 72, fx=80.0)
    return [
        camera_frame_of(
            table_top_scene(), K, look_at((1.4, 0.3, 0.9), (0.6, 0.0, 0.05)), 96, 72, 'a'
        ),
        camera_frame_of(
            table_top_scene(), K, look_at((0.3, -0.8, 0.7), (0.6, 0.0, 0.05)), 96, 72, 'b'
        ),
    ]


def unpack(points, spec=SPEC, fields=VOXEL_CLOUD_FIELDS, point_step=POINT_STEP):
    return unpack_voxel_cloud(points.tobytes(), fields, point_step, len(points), 1, False, spec)


def test_layout_is_the_documented_one():
    assert POINT_STEP == VOXEL_CLOUD_DTYPE.itemsize == 40
    assert [(f.name, f.offset, f.datatype) for f in VOXEL_CLOUD_FIELDS] == [
        ('x', 0, FLOAT32),
        ('y', 4, FLOAT32),
        ('z', 8, FLOAT32),
        ('rgb', 12, FLOAT32),
        ('mean_r', 16, FLOAT32),
        ('mean_g', 20, FLOAT32),
        ('mean_b', 24, FLOAT32),
        ('count', 28, UINT32),
        ('i', 32, UINT16),
        ('j', 34, UINT16),
        ('k', 36, UINT16),
    ]


def test_dense_grid_rebuilt_from_the_cloud_is_bit_identical(frames):
    sparse = voxelize(frames, SPEC)
    assert len(sparse) > 500
    points = pack_voxel_cloud(sparse, SPEC)
    rebuilt = sparse_to_dense(unpack(points), SPEC)
    direct = dense_voxels(frames, SPEC)
    assert rebuilt.view(np.uint32).tobytes() == direct.view(np.uint32).tobytes()
    ijk = SPEC.unravel_index(sparse.indices)
    np.testing.assert_array_equal(points['i'], ijk[:, 0])
    np.testing.assert_array_equal(points['k'], ijk[:, 2])
    np.testing.assert_array_equal(points['count'], sparse.counts)


def test_rgb_is_packed_like_pcl():
    colours = np.array(
        [[1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [0.0, 1.0, -1.0]], np.float32
    )
    bits = packed_rgb(colours).view(np.uint32)
    assert [hex(b) for b in bits] == ['0xff0000', '0xff00', '0xff', '0x80ff00']


def test_unpack_accepts_another_field_order_and_padding(frames):
    sparse = voxelize(frames[:1], SPEC)
    order = list(reversed(VOXEL_CLOUD_FIELDS))
    offsets, fields = 0, []
    for f in order:
        fields.append(CloudField(f.name, offsets, f.datatype))
        offsets += 4 if f.datatype != UINT16 else 2
    dtype = np.dtype(
        {
            'names': [f.name for f in fields],
            'formats': [
                '<f4' if f.datatype == FLOAT32 else '<u4' if f.datatype == UINT32 else '<u2'
                for f in fields
            ],
            'offsets': [f.offset for f in fields],
            'itemsize': 48,
        }
    )
    points = pack_voxel_cloud(sparse, SPEC)
    other = np.zeros(len(points), dtype)
    for name in dtype.names:
        other[name] = points[name]
    back = unpack(other[::-1].copy(), fields=fields, point_step=48)  # unsorted on purpose
    for name in ('indices', 'counts', 'rgb', 'xyz'):
        np.testing.assert_array_equal(getattr(back, name), getattr(sparse, name))


def test_unpack_refuses_what_does_not_fit(frames):
    points = pack_voxel_cloud(voxelize(frames[:1], SPEC), SPEC)
    with pytest.raises(ValueError, match="no field 'count'"):
        unpack(points, fields=[f for f in VOXEL_CLOUD_FIELDS if f.name != 'count'])
    with pytest.raises(ValueError, match="field 'i' has datatype 7"):
        unpack(
            points,
            fields=[
                replace(f, datatype=FLOAT32) if f.name == 'i' else f for f in VOXEL_CLOUD_FIELDS
            ],
        )
    with pytest.raises(ValueError, match='expected point_step'):
        unpack_voxel_cloud(
            points.tobytes()[:-1], VOXEL_CLOUD_FIELDS, POINT_STEP, len(points), 1, False, SPEC
        )
    with pytest.raises(ValueError, match='grid_size mismatch'):
        unpack(points, spec=VoxelGridSpec(SPEC.bounds, 50))
    with pytest.raises(ValueError, match='other scene_bounds'):
        unpack(points, spec=VoxelGridSpec((0.0, -0.5, 0.0, 1.0, 0.5, 1.0), 100))
    twice = np.zeros(len(points) + 1, VOXEL_CLOUD_DTYPE)
    twice[:-1] = points
    twice[-1] = points[0]
    with pytest.raises(ValueError, match='repeats a cell'):
        unpack(twice)


def test_empty_cloud_round_trips():
    points = pack_voxel_cloud(SparseVoxels.empty(), SPEC)
    assert points.tobytes() == b''
    assert len(unpack(points)) == 0
