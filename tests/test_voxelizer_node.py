"""The installed `voxelizer` node with real rclpy: synthetic RGB-D in, /gnfactor/voxels out.

Good frames give the cloud that rebuilds dense_voxels() bit for bit; each kind of bad input is
logged, publishes nothing for its frame, and the next good frame still goes through.
"""

from __future__ import annotations

import array
import itertools
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_perception.calibration import load_camera_extrinsics, save_camera_extrinsics
from gnfactor_perception.image_conversion import depth_image_metres
from gnfactor_perception.synthetic import look_at, pinhole, render, table_top_scene, to_16uc1
from gnfactor_perception.voxel_cloud import VOXEL_CLOUD_FIELDS, sparse_from_cloud
from gnfactor_perception.voxelization import (
    CameraFrame,
    VoxelGridSpec,
    dense_voxels,
    sparse_to_dense,
)

from support import read_log, wait_for

SPEC = VoxelGridSpec((0.2, -0.5, 0.0, 1.2, 0.5, 1.0), 100)  # the node's default
W, H = 64, 48
K = pinhole(W, H, fx=55.0)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
_stamps = itertools.count(100)


def next_stamp() -> Time:
    return Time(sec=next(_stamps), nanosec=250_000_000)


def calibration(tmp_path, name, eye):
    """Write a calibration file for a camera at `eye` looking at the table; return (path, T)."""
    T = look_at(eye, (0.6, 0.0, 0.05))
    path = tmp_path / f'{name}.yaml'
    save_camera_extrinsics(path, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat())
    return path, load_camera_extrinsics(path)  # the pose exactly as the node reads it


class Camera:
    """Publishers of one camera namespace and the frames it renders."""

    def __init__(self, probe, namespace, T, qos=RELIABLE, size=(W, H)):
        self.namespace, self.T, self.size = namespace, T, size
        self.color = probe.create_publisher(Image, f'{namespace}/color/image_raw', qos)
        self.depth = probe.create_publisher(
            Image, f'{namespace}/aligned_depth_to_color/image_raw', qos
        )
        self.info = probe.create_publisher(CameraInfo, f'{namespace}/color/camera_info', qos)
        w, h = size
        self.K = pinhole(w, h, fx=55.0 * w / W)
        rgb, depth = render(table_top_scene(), self.K, T, w, h)
        self.rgb, self.depth_mm = rgb, to_16uc1(depth)

    def connected(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in (self.color, self.depth, self.info))

    def frame(self) -> CameraFrame:
        """Return what the node should make of this camera's images (same conversions)."""
        h, w = self.depth_mm.shape
        metres = depth_image_metres(self.depth_mm.tobytes(), '16UC1', h, w, 2 * w)
        return CameraFrame(self.rgb, metres, self.K, self.T)

    def send_info(self, stamp, k=None):
        w, h = self.size
        self.info.publish(
            CameraInfo(
                header=header(stamp),
                width=w,
                height=h,
                k=(self.K if k is None else k).ravel().tolist(),
                distortion_model='plumb_bob',
                d=[0.0] * 5,
            )
        )

    def send(self, stamp, color=None, depth=None, info=True):
        if info:
            self.send_info(stamp)
        self.color.publish(color or image(self.rgb, 'rgb8', stamp))
        self.depth.publish(depth or image(self.depth_mm, '16UC1', stamp))


def header(stamp):
    from std_msgs.msg import Header

    return Header(stamp=stamp, frame_id='camera_color_optical_frame')


def image(pixels, encoding, stamp, data=None):
    h, w = pixels.shape[:2]
    buffer = array.array('B')
    buffer.frombytes(pixels.tobytes() if data is None else data)
    return Image(
        header=header(stamp),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=pixels.strides[0],
        data=buffer,
    )


class Listener:
    """Collects /gnfactor/voxels clouds and /diagnostics statuses on the probe node."""

    def __init__(self, probe):
        self.clouds: dict[tuple[int, int], PointCloud2] = {}
        self.diagnostics: list = []
        self.lock = threading.Lock()
        probe.create_subscription(PointCloud2, '/gnfactor/voxels', self._cloud, RELIABLE)
        probe.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 10)

    def _cloud(self, msg):
        with self.lock:
            self.clouds[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg

    def _diag(self, msg):
        with self.lock:
            self.diagnostics += [s for s in msg.status if s.name.startswith('voxelizer')]

    def cloud(self, stamp):
        with self.lock:
            return self.clouds.get((stamp.sec, stamp.nanosec))

    def latest_values(self) -> dict[str, str]:
        with self.lock:
            return (
                {kv.key: kv.value for kv in self.diagnostics[-1].values} if self.diagnostics else {}
            )


def voxelizer(files, **parameters):
    """Return the installed node: its parameter file, `files` as calibration_files (None: unset)."""
    if files is not None:
        parameters['calibration_files'] = [str(f) for f in files]
    return NodeProcess(
        'gnfactor_perception',
        'voxelizer',
        params_files=[share_path('gnfactor_perception', 'config', 'voxelizer.yaml')],
        parameters={'diagnostics_period': 0.3, **parameters},
    )


def retry(send, done, timeout, what, period=0.6):
    """Call send() until done() (message loss on best-effort links is allowed for)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        send()
        try:
            wait_for(done, min(period, deadline - time.monotonic()), what)
            return
        except pytest.fail.Exception:
            continue
    pytest.fail(f'timed out after {timeout:.1f} s waiting for {what}')


def good_frame_goes_through(cam, listener, timeout=10.0):
    """Send good frames (new stamps) until one comes back as a cloud; return (stamp, cloud)."""
    sent = []

    def send():
        sent.append(next_stamp())
        cam.send(sent[-1])

    retry(send, lambda: any(listener.cloud(s) for s in sent), timeout, 'a cloud of a good frame')
    stamp = next(s for s in sent if listener.cloud(s))
    return stamp, listener.cloud(stamp)


def bad_frame_is_logged(tmp_path, send_bad, expected, timeout=10.0):
    """Send a bad frame (new stamp each try) until the log shows `expected`; return stamps."""
    sent = []

    def send():
        sent.append(next_stamp())
        send_bad(sent[-1])

    retry(send, lambda: expected in read_log(tmp_path, 'voxelizer'), timeout, repr(expected))
    return sent


def test_cloud_of_synthetic_frames_and_every_kind_of_bad_input(graph, probe, tmp_path):
    path, T = calibration(tmp_path, 'camera', (1.35, 0.25, 0.75))
    g = graph(voxelizer([path]))
    listener = Listener(probe)
    cam = Camera(probe, '/camera/camera', T)
    wait_for(cam.connected, 20.0, 'the voxelizer to subscribe to the camera topics')

    # No CameraInfo yet: the frame is dropped with an error naming the camera_info topic.
    bad = bad_frame_is_logged(
        tmp_path,
        lambda s: cam.send(s, info=False),
        '/camera/camera/color/camera_info: no CameraInfo received yet',
    )
    stamp, cloud = good_frame_goes_through(cam, listener)
    assert not any(listener.cloud(s) for s in bad)

    # The cloud: link_base, the colour stamp, the documented fields, and the exact dense grid.
    assert cloud.header.frame_id == 'link_base'
    assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
    assert [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields] == [
        (f.name, f.offset, f.datatype, f.count) for f in VOXEL_CLOUD_FIELDS
    ]
    assert cloud.height == 1 and cloud.is_dense and cloud.width > 50
    assert cloud.row_step == cloud.point_step * cloud.width
    rebuilt = sparse_to_dense(sparse_from_cloud(cloud, SPEC), SPEC)
    expected = dense_voxels([cam.frame()], SPEC)
    # np.array_equal, not bytes ==: pytest's diff of two grids would take many minutes
    assert np.array_equal(rebuilt.view(np.uint32), expected.view(np.uint32)), (
        f'{int(np.count_nonzero(rebuilt.view(np.uint32) != expected.view(np.uint32)))} cells differ'
    )

    # Each kind of bad input: logged with its topic, nothing published, the next frame works.
    color_topic = '/camera/camera/color/image_raw'
    depth_topic = '/camera/camera/aligned_depth_to_color/image_raw'
    cases = [
        (
            lambda s: cam.send(s, color=image(cam.rgb, 'yuv422', s)),
            f"{color_topic}: unsupported colour encoding 'yuv422'",
        ),
        (
            lambda s: cam.send(
                s, depth=image(cam.depth_mm, '16UC1', s, data=cam.depth_mm.tobytes()[:-6])
            ),
            f'{depth_topic}: data has {W * H * 2 - 6} bytes but height * step',
        ),
        (
            lambda s: cam.send(s, depth=image(cam.depth_mm[::2, ::2].copy(), '16UC1', s)),
            f'{depth_topic}: depth image is {W // 2}x{H // 2} but the colour image is {W}x{H}',
        ),
        (
            lambda s: cam.send(s, depth=image(cam.depth_mm, 'bgr8', s)),
            f"{depth_topic}: unsupported depth encoding 'bgr8'",
        ),
    ]
    for send_bad, expected_log in cases:
        bad = bad_frame_is_logged(tmp_path, send_bad, expected_log)
        good_frame_goes_through(cam, listener)
        assert not any(listener.cloud(s) for s in bad), expected_log

    # A CameraInfo with zero focal length: logged; frames are dropped until a good one comes.
    bad_frame_is_logged(
        tmp_path,
        lambda s: cam.send_info(s, k=np.zeros((3, 3))),
        '/camera/camera/color/camera_info: CameraInfo.k: focal length fx=0.0',
    )
    # The log line comes first; the diagnostics (every 0.3 s) count the drop in a later message.
    wait_for(
        lambda: 'dropped bad_camera_info' in listener.latest_values(),
        10.0,
        'the diagnostics counting the bad CameraInfo',
    )
    before = int(listener.latest_values()['dropped bad_camera_info'])
    bad = [next_stamp() for _ in range(2)]
    for s in bad:
        cam.send(s, info=False)
    wait_for(
        lambda: int(listener.latest_values()['dropped bad_camera_info']) >= before + 2,
        10.0,
        'the zero-K frames counted as dropped',
    )
    good_frame_goes_through(cam, listener)
    assert not any(listener.cloud(s) for s in bad)

    # Colour and depth 0.5 s apart never pair: both dropped and counted, nothing published.
    lone = next_stamp()
    cam.send_info(lone)
    cam.color.publish(image(cam.rgb, 'rgb8', lone))
    cam.depth.publish(image(cam.depth_mm, '16UC1', Time(sec=lone.sec, nanosec=750_000_000)))
    good_frame_goes_through(cam, listener)
    assert listener.cloud(lone) is None

    # realsense2_camera's sensor-data QoS (best effort) is received as well as reliable.
    best_effort = Camera(probe, '/camera/camera', T, qos=BEST_EFFORT)
    good_frame_goes_through(best_effort, listener)

    # Diagnostics are periodic: wait for one issued after the last cloud above, not the first
    # that shows the unpaired frame (under load it can come between two of the good frames).
    wait_for(
        lambda: (
            int(listener.latest_values().get('dropped unpaired_color', 0)) >= 1
            and int(listener.latest_values().get('frames_out', 0)) >= 8
        ),
        10.0,
        'unpaired frames and every cloud in the diagnostics',
    )
    values = listener.latest_values()
    assert int(values['dropped bad_color']) >= 1 and int(values['dropped bad_depth']) >= 3
    assert int(values['dropped bad_camera_info']) >= 3
    assert int(values[f'frames_in {color_topic}']) >= 10
    assert float(values['processing_ms max']) > 0
    assert values['scene_bounds'] == '[0.2, -0.5, 0.0, 1.2, 0.5, 1.0]'
    assert values['grid_size'] == '100'
    assert g.failed() == {}  # still running


def test_two_cameras_fuse_and_the_rate_limit_holds(graph, probe, tmp_path):
    path_a, T_a = calibration(tmp_path, 'a', (1.35, 0.25, 0.75))
    path_b, T_b = calibration(tmp_path, 'b', (0.35, -0.75, 0.7))
    graph(
        voxelizer(
            [path_a, path_b],
            cameras=['/cam_a', '/cam_b'],
            max_rate=10.0,
            input_reliability='reliable',
        )
    )
    listener = Listener(probe)
    a, b = Camera(probe, '/cam_a', T_a), Camera(probe, '/cam_b', T_b, size=(48, 36))
    wait_for(lambda: a.connected() and b.connected(), 20.0, 'subscriptions of both cameras')
    stamps = [Time(sec=500, nanosec=n * 33_000_000) for n in range(6)]  # 30 Hz
    a.send_info(stamps[0])
    b.send_info(stamps[0])
    time.sleep(0.5)  # CameraInfo first: it travels on its own topic
    for s in stamps:
        b.send(s)
        a.send(s)
        time.sleep(0.033)
    wait_for(lambda: listener.cloud(stamps[3]) is not None, 10.0, 'the second fused cloud')
    time.sleep(0.5)
    got = [s for s in stamps if listener.cloud(s) is not None]
    assert [(s.nanosec // 1_000_000) for s in got] == [0, 99]  # 10 Hz out of 30 Hz
    fused = sparse_to_dense(sparse_from_cloud(listener.cloud(stamps[0]), SPEC), SPEC)
    expected = dense_voxels([a.frame(), b.frame()], SPEC)
    # np.array_equal, not bytes ==: pytest's diff of two grids would take many minutes
    assert np.array_equal(fused.view(np.uint32), expected.view(np.uint32)), (
        f'{int(np.count_nonzero(fused.view(np.uint32) != expected.view(np.uint32)))} cells differ'
    )
    alone = dense_voxels([a.frame()], SPEC)
    assert np.count_nonzero(fused[9]) > np.count_nonzero(alone[9])
    wait_for(
        lambda: int(listener.latest_values().get('dropped rate_limited', 0)) == 4,
        5.0,
        'four rate-limited frames in the diagnostics',
    )


GOOD_FILE = 'translation: [1.3, 0.2, 0.7]\nrotation_xyzw: [0, 0, 0, 1]\n'


@pytest.mark.parametrize(
    'content, parameters, expected',
    [
        (None, {}, 'does not exist'),
        ('translation: [1, 2\n', {}, 'cannot be read as YAML'),
        ('translation: [0, 0, 0]\nrotation_xyzw: [0, 0, 0, 3]\n', {}, 'expected a unit quaternion'),
        ('', {}, 'parameter calibration_files is required'),
        (GOOD_FILE, {'grid_size': 0}, 'grid_size must be an integer'),
        (GOOD_FILE, {'scene_bounds': [0.0, 0.0, 0.0, 1.0, 1.0]}, 'scene bounds must be 6'),
        (GOOD_FILE, {'cameras': ['/a', '/b']}, 'calibration_files has 1 entries for 2 cameras'),
    ],
)
def test_bad_calibration_or_parameters_stop_start_up(
    graph, tmp_path, content, parameters, expected
):
    path = tmp_path / 'cam.yaml'
    if content:
        path.write_text(content)
    g = graph(voxelizer([path] if content != '' else None, **parameters))
    wait_for(lambda: g.failed(), 20.0, 'the voxelizer to exit')
    assert g.failed() == {'voxelizer': 1}
    log = read_log(tmp_path, 'voxelizer')
    assert 'cannot start' in log and expected in log
    if content not in ('', GOOD_FILE):
        assert str(path) in log
