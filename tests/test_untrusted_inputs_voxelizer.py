"""Untrusted input to `voxelizer` (gnfactor_perception) beyond tests/test_voxelizer_node.py's.

Images too big to queue, invalid stamps, NaN intrinsics, a stream of changing intrinsics.

One voxelizer (max_image_pixels = one 64x48 frame) serves the module; after each bad input it
must be alive, log the reason, publish nothing for that frame and still make the exact cloud of
the next good frame.
Run: . scripts/env.sh && python -m pytest -q tests/test_untrusted_inputs_voxelizer.py
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from test_voxelizer_node import (
    SPEC,
    Camera,
    H,
    Listener,
    W,
    bad_frame_is_logged,
    calibration,
    good_frame_goes_through,
    image,
    next_stamp,
    voxelizer,
)

from gnfactor_perception.voxel_cloud import sparse_from_cloud
from gnfactor_perception.voxelization import dense_voxels, sparse_to_dense

from support import wait_for
from untrusted_support import ModuleGraph, ModuleProbe

COLOR = '/camera/camera/color/image_raw'
DEPTH = '/camera/camera/aligned_depth_to_color/image_raw'
INFO = '/camera/camera/color/camera_info'


@pytest.fixture(scope='module')
def env(tmp_path_factory):
    base = tmp_path_factory.mktemp('untrusted_voxelizer')
    path, T = calibration(base, 'camera', (1.35, 0.25, 0.75))
    graph = ModuleGraph(base)
    probe = ModuleProbe('untrusted_voxelizer_probe')
    listener = Listener(probe.node)
    cam = Camera(probe.node, '/camera/camera', T)
    graph.start(voxelizer([path], max_image_pixels=W * H, log_throttle=0.0))
    wait_for(cam.connected, 30.0, 'the voxelizer to subscribe to the camera topics')
    good_frame_goes_through(cam, listener, timeout=30.0)
    yield SimpleNamespace(graph=graph, base=base, cam=cam, listener=listener)
    graph.stop()
    probe.close()


def exact_cloud_of_a_good_frame(env, tries: int = 5) -> None:
    """Check a good frame still gives the cloud that rebuilds dense_voxels bit for bit.

    The voxelizer uses each camera's latest CameraInfo. After a test sent other intrinsics,
    the first good frame may still meet the last of them (CameraInfo and images are separate
    topics and can arrive out of order under load), so a few good frames are tried.
    """
    expected = dense_voxels([env.cam.frame()], SPEC).view(np.uint32)
    differing = []
    for _ in range(tries):
        _, cloud = good_frame_goes_through(env.cam, env.listener)
        rebuilt = sparse_to_dense(sparse_from_cloud(cloud, SPEC), SPEC).view(np.uint32)
        if np.array_equal(rebuilt, expected):
            break
        # (not `assert bytes == bytes`: pytest's diff of two grids takes many minutes)
        differing.append(int(np.count_nonzero(rebuilt != expected)))
    else:
        pytest.fail(f'no good frame of {tries} gave the exact cloud: cells differing {differing}')
    assert env.graph.alive('voxelizer'), env.graph.log('voxelizer')[-3000:]


def test_images_too_big_to_queue_are_refused_on_arrival(env):
    cam = env.cam
    big_rgb = np.zeros((H * 2, W * 2, 3), np.uint8)
    cases = [
        (
            lambda s: cam.send(s, color=image(big_rgb, 'rgb8', s)),
            f'{COLOR}: rgb8 image is {2 * W}x{2 * H} = {4 * W * H} pixels, '
            'more than max_image_pixels '
            f'({W * H}); nothing published for this frame',
        ),
        (
            lambda s: cam.send(
                s, depth=image(np.zeros((1, 1), np.uint16), '16UC1', s, data=bytes(9 * W * H))
            ),
            f'{DEPTH}: 16UC1 image data has {9 * W * H} bytes, '
            f'more than 8 * max_image_pixels ({W * H})',
        ),
    ]
    for send_bad, expected in cases:
        bad = bad_frame_is_logged(env.base, send_bad, expected)
        exact_cloud_of_a_good_frame(env)
        assert not any(env.listener.cloud(s) for s in bad), expected


def test_invalid_stamps_are_refused(env):
    cam = env.cam

    def send_bad(s):
        bad = Time(sec=s.sec, nanosec=1_500_000_000)
        cam.send(bad)

    bad_frame_is_logged(
        env.base, send_bad, f'{COLOR}: header.stamp.nanosec 1500000000 is not below 1e9'
    )
    assert env.listener.cloud(Time(sec=0, nanosec=0)) is None
    exact_cloud_of_a_good_frame(env)


def test_nan_intrinsics_stop_frames_until_a_good_camera_info(env):
    cam = env.cam
    nan_k = cam.K.copy()
    nan_k[0, 0] = np.nan
    bad_frame_is_logged(
        env.base, lambda s: cam.send_info(s, k=nan_k), f'{INFO}: CameraInfo.k: K must be a finite'
    )
    stamps = [next_stamp() for _ in range(2)]
    for s in stamps:
        cam.send(s, info=False)
    wait_for(
        lambda: (
            f'{INFO}: CameraInfo.k: K must be a finite 3x3 matrix; nothing published'
            in env.graph.log('voxelizer')
        ),
        10.0,
        'the frames after the NaN CameraInfo dropped',
    )
    exact_cloud_of_a_good_frame(env)
    assert not any(env.listener.cloud(s) for s in stamps)


def test_changing_intrinsics_keep_memory_bounded(env):
    cam = env.cam
    for i in range(30):  # every frame with its own focal length: a new ray set each time
        k = cam.K.copy()
        k[0, 0] += 0.5 * (i + 1)
        s = next_stamp()
        cam.send_info(s, k=k)
        cam.send(s, info=False)
    exact_cloud_of_a_good_frame(env)
    per_camera = 22 * W * H  # bytes of cached rays per camera (Voxelizer docstring)
    wait_for(
        lambda: int(env.listener.latest_values().get('frames_out', 0)) >= 8, 10.0, 'diagnostics'
    )
    values = env.listener.latest_values()
    memory = int(values['memory_bytes'])
    assert memory <= 4 * SPEC.num_cells + 8 * per_camera, values  # scratch + at most 8 cameras
    assert values['callback_errors'] == '0' and values['max_image_pixels'] == str(W * H)
    assert int(values['dropped bad_color']) >= 1 and int(values['dropped bad_depth']) >= 1
