"""Voxelization against analytic scenes with known answers (no ROS)."""

import numpy as np
import pytest

from gnfactor_perception.synthetic import (
    Box,
    Plane,
    camera_frame_of,
    look_at,
    pinhole,
    realsense_like,
    render,
)
from gnfactor_perception.voxelization import (
    CameraFrame,
    DenseGrid,
    SparseVoxels,
    VoxelGridSpec,
    Voxelizer,
    backproject_depth,
    dense_voxels,
    pixel_rays,
    sparse_to_dense,
    voxelize,
)

UNIT = VoxelGridSpec((0.0, 0.0, 0.0, 1.0, 1.0, 1.0), 10)  # 10 cm cells
TOP_DOWN = look_at((0.5, 0.5, 2.0), (0.5, 0.5, 0.0), up=(0.0, 1.0, 0.0))


def cells(sparse, spec):
    return {tuple(c) for c in spec.unravel_index(sparse.indices).tolist()}


def test_spec_rejects_bad_bounds_and_grid():
    for bounds in [
        (0, 0, 0, 1, 1),
        (0, 0, 0, 1, 1, float('nan')),
        (0, 0, 1, 1, 1, 1),
        (0, 2, 0, 1, 1, 1),
        'abcdef',
    ]:
        with pytest.raises(ValueError, match='bounds'):
            VoxelGridSpec(bounds, 10)
    for n in [0, -3, 2.5, True, 5000]:
        with pytest.raises(ValueError, match='grid_size'):
            VoxelGridSpec((0, 0, 0, 1, 1, 1), n)
    spec = VoxelGridSpec([0.2, -0.5, 0.0, 1.2, 0.5, 1.0], 100)
    np.testing.assert_allclose(spec.resolution, 0.01)
    assert spec.num_cells == 10**6 and spec.shape == (100, 100, 100)


def test_cell_indices_are_half_open_and_floor():
    # Dyadic cells and faces where p - min is exact, so float64 rounding cannot blur the test.
    spec = VoxelGridSpec((0.0, 0.0, 0.5, 2.0, 1.0, 1.5), 8)
    res = spec.resolution
    points = np.array(
        [
            spec.lower,  # min corner: cell 0
            spec.lower + 3 * res,  # exactly on faces: the upper cell
            np.nextafter(spec.lower + 3 * res, -np.inf),  # a hair below: the cell before
            np.nextafter(spec.upper, -np.inf),  # just below max: last cell
            spec.upper,  # max itself: outside
            [np.nextafter(0.0, -1.0), 0.5, 1.0],  # a hair below xmin: outside
            [0.1, np.nan, 1.0],
        ]
    )
    ijk, inside = spec.cell_indices(points)
    assert inside.tolist() == [True, True, True, True, False, False, False]
    assert ijk[:4].tolist() == [[0, 0, 0], [3, 3, 3], [2, 2, 2], [7, 7, 7]]
    assert spec.unravel_index(spec.linear_index([[1, 2, 3]])).tolist() == [[1, 2, 3]]
    assert spec.linear_index([[1, 2, 3]]).tolist() == [(1 * 8 + 2) * 8 + 3]
    np.testing.assert_allclose(spec.cell_centres([[0, 0, 0]]), [spec.lower + res / 2])


def test_pixel_rays_use_pixel_centres():
    K = pinhole(8, 6, fx=4.0, fy=2.0, cx=3.0, cy=2.0)
    rays = pixel_rays(K, 6, 8).T.reshape(6, 8, 3)
    np.testing.assert_allclose(rays[2, 3], [0, 0, 1])  # the principal point
    np.testing.assert_allclose(rays[2, 7], [1.0, 0, 1])  # 4 px right = fx
    np.testing.assert_allclose(rays[0, 3], [0, -1.0, 1])  # 2 px up = fy
    depth = np.full((6, 8), 2.0)
    T = look_at((0, 0, 1), (0, 0, 0), up=(0, 1, 0))
    p = backproject_depth(depth, K, T).reshape(6, 8, 3)
    np.testing.assert_allclose(p[2, 3], [0, 0, -1], atol=1e-12)  # 2 m below a camera at z=1
    np.testing.assert_allclose(p[2, 7], [2, 0, -1], atol=1e-12)  # image right = base +x


def test_plane_at_known_depth_fills_exactly_its_cells():
    # Camera 2 m above z = 0.35 (mid-cell 3), a footprint narrower than the bounds.
    K = pinhole(120, 90, fx=300.0)
    frame = camera_frame_of([Plane((0, 0, 0.35), (0, 0, 1))], K, TOP_DOWN, 120, 90)
    sparse = voxelize([frame], UNIT)
    depth = 2.0 - 0.35
    # Extreme pixel centres: x = 0.5 + (u - cx) / fx * depth, y = 0.5 - (v - cy) / fy * depth.
    xs = 0.5 + (np.array([0, 119]) - 59.5) / 300.0 * depth
    ys = 0.5 - (np.array([89, 0]) - 44.5) / 300.0 * depth
    i_range = range(int(np.floor(xs[0] * 10)), int(np.floor(xs[1] * 10)) + 1)
    j_range = range(int(np.floor(ys[0] * 10)), int(np.floor(ys[1] * 10)) + 1)
    assert cells(sparse, UNIT) == {(i, j, 3) for i in i_range for j in j_range}
    assert sparse.counts.sum() == 120 * 90
    np.testing.assert_allclose(sparse.xyz[:, 2], 0.35, atol=1e-6)
    ijk = UNIT.unravel_index(sparse.indices)
    u = (sparse.xyz - UNIT.lower) / UNIT.resolution
    assert np.all((u >= ijk - 1e-6) & (u < ijk + 1 + 1e-6))  # each mean lies in its cell
    assert np.all(np.diff(sparse.indices) > 0)  # sorted, no duplicate


def test_plane_covering_the_bounds_fills_one_whole_layer():
    K = pinhole(200, 200, fx=100.0)  # 1.65 m each side of the axis at the plane
    frame = camera_frame_of([Plane((0, 0, 0.35), (0, 0, 1))], K, TOP_DOWN, 200, 200)
    sparse = voxelize([frame], UNIT)
    assert cells(sparse, UNIT) == {(i, j, 3) for i in range(10) for j in range(10)}


def test_axes_i_is_x_j_is_y_k_is_z():
    # One small box near (0.15, 0.45, 0.85): only cell (1, 4, 8) of the dense grid is occupied.
    vox = Voxelizer(UNIT)
    points = np.array([[0.13, 0.44, 0.82], [0.17, 0.46, 0.88]])
    colours = np.array([[255, 0, 0], [255, 0, 0]], np.uint8)
    dense = sparse_to_dense(vox.voxelize_points(points, colours), UNIT)
    assert dense.shape == (10, 10, 10, 10) and dense.dtype == np.float32
    assert np.argwhere(dense[9]).tolist() == [[1, 4, 8]]
    np.testing.assert_allclose(dense[3:6, 1, 4, 8], [0.15, 0.45, 0.85], atol=1e-6)
    np.testing.assert_allclose(dense[0:3, 1, 4, 8], [1.0, -1.0, -1.0])
    assert np.count_nonzero(dense[[0, 1, 2, 3, 4, 5, 9]]) == 7  # only that cell's values
    # Index channels everywhere, empty cells included.
    i, j, k = np.meshgrid(np.arange(10), np.arange(10), np.arange(10), indexing='ij')
    np.testing.assert_array_equal(dense[6], (i / 10).astype(np.float32))
    np.testing.assert_array_equal(dense[7], (j / 10).astype(np.float32))
    np.testing.assert_array_equal(dense[8], (k / 10).astype(np.float32))
    # The same through a camera: a wall at x = 0.75 seen from +x fills only slice i = 7.
    T = look_at((2.0, 0.5, 0.5), (0.0, 0.5, 0.5))
    frame = camera_frame_of([Plane((0.75, 0, 0), (1, 0, 0))], pinhole(40, 40, 30.0), T, 40, 40)
    occupied = np.argwhere(dense_voxels([frame], UNIT)[9])
    assert set(occupied[:, 0].tolist()) == {7}
    assert len({(a, b) for a, b in occupied[:, 1:].tolist()}) == 100


CUBE = Box((0.25, 0.25, 0.25), (0.75, 0.75, 0.75))


def cube_views(width=64):
    """Six cameras, one facing each face of CUBE (each sees only that face)."""
    K = pinhole(width, width, fx=width * 1.2)
    centre = np.array([0.5, 0.5, 0.5])
    frames = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            eye = centre.copy()
            eye[axis] += sign * 2.0
            up = (0.0, 0.0, 1.0) if axis != 2 else (0.0, 1.0, 0.0)
            frames.append(
                camera_frame_of(
                    [CUBE], K, look_at(eye, centre, up), width, width, f'cam{axis}{sign:+.0f}'
                )
            )
    return frames


def test_cube_seen_from_six_sides_is_its_shell_of_cells():
    sparse = voxelize(cube_views(), UNIT)
    shell = {
        (i, j, k)
        for i in range(2, 8)
        for j in range(2, 8)
        for k in range(2, 8)
        if {i, j, k} & {2, 7}
    }
    assert len(shell) == 6**3 - 4**3
    assert cells(sparse, UNIT) == shell


def test_points_on_cell_faces_go_to_the_upper_cell():
    # Dyadic set-up so float32 is exact: 1/8 m cells, fx = 8, camera 2.5 m above, looking down.
    spec = VoxelGridSpec((0.0, 0.0, 0.0, 1.0, 1.0, 1.0), 8)
    K = pinhole(8, 8, fx=8.0, cx=3.5, cy=3.5)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical z down, image down = base -y
    T[:3, 3] = [0.5, 0.5, 2.5]
    rgb = np.zeros((8, 8, 3), np.uint8)

    def occupied(depth):
        frame = CameraFrame(rgb, np.full((8, 8), depth, np.float32), K, T)
        return cells(voxelize([frame], spec), spec)

    assert {c[2] for c in occupied(2.0)} == {4}  # z = 0.5: the face between layers 3 and 4
    assert {c[2] for c in occupied(2.5)} == {0}  # z = 0 = zmin: inside
    assert occupied(1.5) == set()  # z = 1 = zmax: outside (half-open)
    assert {c[2] for c in occupied(2.125)} == {3}  # z = 0.375: the face between 2 and 3
    # At depth 2, pixel columns land at x = 0.5 + (u - 3.5) / 4: -0.375, -0.125 (outside),
    # 0.125, 0.375, 0.625, 0.875 (faces: the upper cells 1, 3, 5, 7), 1.125, 1.375 (outside).
    assert {(c[0], c[1]) for c in occupied(2.0)} == {
        (i, j) for i in (1, 3, 5, 7) for j in (1, 3, 5, 7)
    }


def test_bounds_and_depth_range_clip():
    K = pinhole(60, 60, fx=20.0)  # wide: the plane extends far past the bounds
    plane = [Plane((0, 0, 0.35), (0, 0, 1))]
    rgb, depth = render(plane, K, TOP_DOWN, 60, 60)
    frame = CameraFrame(rgb, depth, K, TOP_DOWN)
    points = backproject_depth(depth, K, TOP_DOWN)
    in_box = np.all((points >= 0) & (points < 1), axis=1)
    assert 0 < in_box.sum() < 3600
    assert voxelize([frame], UNIT).counts.sum() == in_box.sum()
    # The plane is 1.65 m away: a depth range that excludes it leaves nothing; inclusive ends.
    assert len(voxelize([frame], UNIT, min_depth=1.7, max_depth=3.0)) == 0
    assert len(voxelize([frame], UNIT, min_depth=0.1, max_depth=1.6)) == 0
    d = float(depth.max())  # the plane's float32 depth: exactly at both ends
    assert voxelize([frame], UNIT, min_depth=d, max_depth=d).counts.sum() == in_box.sum()
    assert len(voxelize([frame], UNIT, min_depth=d, max_depth=np.nextafter(d, 2.0))) > 0
    assert len(voxelize([frame], UNIT, min_depth=np.nextafter(d, 2.0), max_depth=3.0)) == 0
    for bad in [(0.0, 3.0), (2.0, 1.0), (0.1, float('inf'))]:
        with pytest.raises(ValueError, match='depth range'):
            Voxelizer(UNIT, *bad)


def test_zero_nan_inf_and_negative_depth_make_no_points():
    K = pinhole(4, 4, fx=40.0)
    rgb = np.full((4, 4, 3), 7, np.uint8)
    bad = np.array([0.0, np.nan, np.inf, -np.inf, -1.5, 0.0, 0.0, np.nan] * 2, np.float32)
    assert len(voxelize([CameraFrame(rgb, bad.reshape(4, 4), K, TOP_DOWN)], UNIT)) == 0
    mixed = bad.copy()
    mixed[[3, 9]] = 1.65  # two good pixels
    sparse = voxelize([CameraFrame(rgb, mixed.reshape(4, 4), K, TOP_DOWN)], UNIT)
    assert sparse.counts.sum() == 2 and np.all(np.isfinite(sparse.xyz))


def test_realsense_like_holes_and_noise_keep_the_cells():
    K = pinhole(160, 120, fx=300.0)
    rgb, depth = render([Plane((0, 0, 0.35), (0, 0, 1))], K, TOP_DOWN, 160, 120)
    clean = voxelize([CameraFrame(rgb, depth, K, TOP_DOWN)], UNIT)
    noisy_depth = realsense_like(depth, np.random.default_rng(3), hole_fraction=0.2)
    noisy = voxelize([CameraFrame(rgb, noisy_depth, K, TOP_DOWN)], UNIT)
    assert cells(noisy, UNIT) == cells(clean, UNIT)
    assert noisy.counts.sum() == np.count_nonzero(noisy_depth)
    np.testing.assert_allclose(noisy.xyz[:, 2], 0.35, atol=2e-3)
    np.testing.assert_allclose(noisy.xyz[:, :2], clean.xyz[:, :2], atol=5e-3)


def test_two_views_fuse_into_the_single_view_cells():
    scene = [Box((0.3, 0.3, 0.0), (0.7, 0.7, 0.45))]  # the top face is seen by both cameras
    K = pinhole(80, 60, fx=90.0)
    a = camera_frame_of(scene, K, look_at((0.5, -0.6, 1.4), (0.5, 0.5, 0.3)), 80, 60, 'a')
    b = camera_frame_of(scene, K, look_at((1.6, 0.5, 1.2), (0.5, 0.5, 0.3)), 80, 60, 'b')
    sa, sb, fused = voxelize([a], UNIT), voxelize([b], UNIT), voxelize([a, b], UNIT)
    assert cells(fused, UNIT) == cells(sa, UNIT) | cells(sb, UNIT)
    both = np.intersect1d(sa.indices, sb.indices)
    assert len(both) >= 4  # they do overlap (the top face)
    for single, other in ((sa, sb), (sb, sa)):
        only = np.isin(single.indices, other.indices, invert=True)
        at = np.searchsorted(fused.indices, single.indices[only])
        np.testing.assert_array_equal(fused.counts[at], single.counts[only])
        np.testing.assert_array_equal(fused.xyz[at], single.xyz[only])
        np.testing.assert_array_equal(fused.rgb[at], single.rgb[only])
    ia, ib, ifu = (np.searchsorted(s.indices, both) for s in (sa, sb, fused))
    np.testing.assert_array_equal(fused.counts[ifu], sa.counts[ia] + sb.counts[ib])
    weighted = (sa.xyz[ia] * sa.counts[ia, None] + sb.xyz[ib] * sb.counts[ib, None]) / (
        sa.counts[ia] + sb.counts[ib]
    )[:, None]
    np.testing.assert_allclose(fused.xyz[ifu], weighted, atol=1e-6)


def reference_voxels(frames, spec, min_depth=0.1, max_depth=3.0):
    """Dense per-point loop in float64: {cell: (count, sum xyz, sum rgb)} and near-face cells."""
    acc, near_face = {}, set()
    for f in frames:
        p = backproject_depth(f.depth, f.K, f.T_base_optical)
        d = f.depth.reshape(-1)
        rgb = f.rgb.reshape(-1, 3).astype(np.float64)
        for n in range(len(d)):
            if not (min_depth <= d[n] <= max_depth):
                continue
            u = (p[n] - spec.lower) / spec.resolution
            if np.any(u < -1e-4) or np.any(u >= spec.grid_size + 1e-4):
                continue
            cell = tuple(np.floor(u).astype(int).tolist())
            if np.any(np.abs(u - np.rint(u)) < 1e-4):
                near_face.add(cell)
                continue
            c, s, r = acc.get(cell, (0, 0.0, 0.0))
            acc[cell] = (c + 1, s + p[n], r + rgb[n])
    return acc, near_face


def test_matches_a_per_point_float64_reference():
    rng = np.random.default_rng(7)
    scene = [
        Plane((0, 0, 0.02), (0, 0, 1)),
        Box((0.3, 0.2, 0.0), (0.55, 0.45, 0.3), (10, 200, 90)),
        Box((0.6, 0.6, 0.0), (0.8, 0.7, 0.5), (240, 240, 10)),
    ]
    K = pinhole(48, 36, fx=40.0)
    T = look_at((1.3, -0.4, 1.1), (0.5, 0.5, 0.1))
    rgb, depth = render(scene, K, T, 48, 36)
    rgb = rng.integers(0, 256, rgb.shape, dtype=np.uint8)  # every pixel its own colour
    frame = CameraFrame(rgb, realsense_like(depth, rng), K, T)
    sparse = voxelize([frame], UNIT)
    acc, near_face = reference_voxels([frame], UNIT)
    got = {tuple(c): n for n, c in enumerate(UNIT.unravel_index(sparse.indices).tolist())}
    assert set(acc) - near_face <= set(got)
    assert set(got) - set(acc) <= near_face
    checked = 0
    for cell, (count, xyz_sum, rgb_sum) in acc.items():
        if cell in near_face:
            continue
        n = got[cell]
        assert sparse.counts[n] == count
        np.testing.assert_allclose(sparse.xyz[n], xyz_sum / count, atol=1e-5)
        np.testing.assert_allclose(sparse.rgb[n], rgb_sum / count / 127.5 - 1, atol=1e-6)
        checked += 1
    assert checked > 50


def test_inside_test_is_exact_for_random_cameras():
    # Which pixels make points must be the float64 answer "min <= p < max and the depth in
    # range", not a float32 approximation of it, for any pose.
    rng = np.random.default_rng(11)
    spec = VoxelGridSpec((0.2, -0.5, 0.0, 1.2, 0.5, 1.0), 100)
    for _ in range(5):
        eye = rng.uniform([-0.5, -1.5, 0.3], [2.0, 1.5, 1.8])
        T = look_at(eye, rng.uniform([0.3, -0.4, 0.0], [1.1, 0.4, 0.5]))
        K = pinhole(40, 30, fx=rng.uniform(20, 60))
        depth = rng.uniform(0.0, 3.5, (30, 40)).astype(np.float32)
        frame = CameraFrame(np.zeros((30, 40, 3), np.uint8), depth, K, T)
        p = backproject_depth(depth, K, T)
        d = depth.reshape(-1).astype(np.float64)
        expected = np.all((p >= spec.lower) & (p < spec.upper), axis=1) & (d >= 0.25) & (d <= 2.5)
        assert voxelize([frame], spec, 0.25, 2.5).counts.sum() == expected.sum()


def test_dense_cells_take_the_unpacked_colour_path():
    # 600 points in one cell (> 514: the three-channel path) and 3 in another (packed path).
    rng = np.random.default_rng(1)
    vox = Voxelizer(UNIT)
    dense_pts = rng.uniform(0.41, 0.49, (600, 3))
    sparse_pts = rng.uniform(0.11, 0.19, (3, 3))
    colours = rng.integers(0, 256, (603, 3), dtype=np.uint8)
    both = vox.voxelize_points(np.vstack([dense_pts, sparse_pts]), colours)
    alone = vox.voxelize_points(sparse_pts, colours[600:])
    assert both.counts.tolist() == [3, 600]
    expected = colours.astype(np.float64)
    np.testing.assert_allclose(both.rgb[1], expected[:600].mean(0) / 127.5 - 1, atol=1e-6)
    np.testing.assert_allclose(both.rgb[0], expected[600:].mean(0) / 127.5 - 1, atol=1e-6)
    np.testing.assert_array_equal(both.rgb[0], alone.rgb[0])
    np.testing.assert_allclose(both.xyz[1], dense_pts.mean(0), atol=1e-6)


def test_cached_voxelizer_equals_the_function():
    frames = cube_views(32)
    vox = Voxelizer(UNIT)
    first = vox.voxelize(frames)
    again = vox.voxelize(frames)  # cached rays, reused scratch
    fresh = voxelize(frames, UNIT)
    for s in (again, fresh):
        for name in ('indices', 'counts', 'xyz', 'rgb'):
            np.testing.assert_array_equal(getattr(s, name), getattr(first, name))
    assert np.count_nonzero(dense_voxels(frames, UNIT)[9]) == len(first)


def test_dense_grid_buffer_equals_a_fresh_dense_array_every_frame():
    grid = DenseGrid(UNIT)
    views = cube_views(24)
    sequence = [
        voxelize(views[:2], UNIT),
        voxelize(views[3:], UNIT),
        SparseVoxels.empty(),
        voxelize(views, UNIT),
        voxelize(views[:1], UNIT),
    ]
    for sparse in sequence:
        out = grid.update(sparse)
        assert out is grid.array
        np.testing.assert_array_equal(out, sparse_to_dense(sparse, UNIT))
    empty = sparse_to_dense(SparseVoxels.empty(), UNIT)
    assert not empty[[0, 1, 2, 3, 4, 5, 9]].any() and empty[6, 9, 0, 0] == np.float32(0.9)
    outside = SparseVoxels(
        np.array([UNIT.num_cells]),
        np.ones(1, np.int64),
        np.zeros((1, 3), np.float32),
        np.zeros((1, 3), np.float32),
    )
    with pytest.raises(ValueError, match='outside a 10\\^3 grid'):
        grid.update(outside)
    np.testing.assert_array_equal(grid.update(sequence[0]), sparse_to_dense(sequence[0], UNIT))


def test_camera_frame_rejects_bad_arrays():
    K = pinhole(4, 3, 5.0)
    rgb = np.zeros((3, 4, 3), np.uint8)
    depth = np.ones((3, 4), np.float32)
    with pytest.raises(ValueError, match='rgb must be uint8'):
        CameraFrame(rgb.astype(np.float32), depth, K, TOP_DOWN)
    with pytest.raises(ValueError, match='depth is 3x4 but rgb is 4x3'):
        CameraFrame(rgb, depth.T, K, TOP_DOWN)
    with pytest.raises(ValueError, match='focal length'):
        CameraFrame(rgb, depth, np.diag([0.0, 0.0, 1.0]), TOP_DOWN)
    with pytest.raises(ValueError, match='rigid transform'):
        CameraFrame(rgb, depth, K, np.zeros((4, 4)))


def test_grid_sample_reads_the_dense_grid_with_zyx_coordinates():
    # The documented trap: grid_sample's last grid coordinate indexes the first volume axis.
    torch = pytest.importorskip('torch')
    vox = Voxelizer(UNIT)
    point = np.array([[0.15, 0.45, 0.85]])
    dense = sparse_to_dense(vox.voxelize_points(point, np.full((1, 3), 255, np.uint8)), UNIT)
    volume = torch.from_numpy(dense[9])[None, None]  # [1, 1, X, Y, Z]
    centre = UNIT.cell_centres(UNIT.cell_indices(point)[0])[0]
    normalised = (centre - UNIT.lower) / (UNIT.upper - UNIT.lower) * 2 - 1

    def sample(coords):
        grid = torch.tensor(coords, dtype=torch.float32).reshape(1, 1, 1, 1, 3)
        return torch.nn.functional.grid_sample(volume, grid, align_corners=False).item()

    assert sample(normalised[::-1].copy()) == pytest.approx(1.0)  # (z, y, x): the cell
    assert sample(normalised) == pytest.approx(0.0)  # (x, y, z): elsewhere


def test_voxelize_is_safe_from_several_threads():
    # voxelize() keeps one cached Voxelizer per thread (its scratch is not shareable).
    import threading

    frames = cube_views(24)
    expected = voxelize(frames, UNIT)
    results, errors = [], []

    def work():
        try:
            for _ in range(5):
                results.append(voxelize(frames, UNIT))
        except Exception as exc:  # reported below; a thread cannot fail the test itself
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 15
    for r in results:
        np.testing.assert_array_equal(r.indices, expected.indices)
        np.testing.assert_array_equal(r.xyz, expected.xyz)


def test_cached_camera_rays_stay_bounded_under_changing_intrinsics(monkeypatch):
    import gnfactor_perception.voxelization as vz

    frame = cube_views(32)[0]
    per_camera = vz._CameraGeometry(frame.K, frame.T_base_optical, 32, 32, UNIT, 0.1, 3.0).nbytes
    monkeypatch.setattr(vz, '_RAY_CACHE_BYTES', 3 * per_camera)  # room for three cameras
    vox = Voxelizer(UNIT)
    reference = vox.voxelize([frame])
    for i in range(40):  # a CameraInfo stream whose focal length changes
        K = frame.K.copy()
        K[0, 0] += i + 1
        vox.voxelize([CameraFrame(frame.rgb, frame.depth, K, frame.T_base_optical)])
        assert len(vox._geometry) <= 3 and vox.nbytes <= vox._slot.nbytes + 3 * per_camera
    again = vox.voxelize([frame])  # evicted long ago: rebuilt, the same cells
    np.testing.assert_array_equal(again.indices, reference.indices)
