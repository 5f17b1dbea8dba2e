"""`voxelizer`: RealSense (or sim) RGB-D topics to GNFactor's voxel observation on /gnfactor/voxels.

Thin node: parameters, QoS, message conversion; the work is in voxelization.py (shared with
training), image_conversion.py, voxel_cloud.py, sync.py and reporting.py.
"""

from __future__ import annotations

import array
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import Header

from gnfactor_common.callback_guard import CallbackGuard
from gnfactor_common.contract import BASE_FRAME, CAMERA_NAMESPACE, DIAGNOSTICS, VOXELS
from gnfactor_common.node_main import StartupError, run_node
from gnfactor_common.parameters import check_ranges, declare_parameters
from gnfactor_common.qos import reliable
from gnfactor_common.throttle import LogThrottle
from gnfactor_perception.calibration import CalibrationError, load_camera_extrinsics
from gnfactor_perception.image_conversion import (
    CameraIntrinsics,
    FrameError,
    camera_frame,
    camera_intrinsics,
    check_image_size,
)
from gnfactor_perception.reporting import VoxelizerStats
from gnfactor_perception.sync import RateLimiter, StampMatcher, stamp_ns
from gnfactor_perception.voxel_cloud import POINT_STEP, VOXEL_CLOUD_FIELDS, pack_voxel_cloud
from gnfactor_perception.voxelization import SparseVoxels, VoxelGridSpec, Voxelizer

FRAME_ID = BASE_FRAME
COLOR, DEPTH = 0, 1


def cloud_message(sparse: SparseVoxels, spec: VoxelGridSpec, header: Header) -> PointCloud2:
    """Return the /gnfactor/voxels message of occupied cells (layout: voxel_cloud.py, link_base)."""
    data = array.array('B')
    data.frombytes(pack_voxel_cloud(sparse, spec).view(np.uint8))
    return PointCloud2(
        header=header,
        height=1,
        width=len(sparse),
        fields=CLOUD_FIELDS,
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * len(sparse),
        data=data,
        is_dense=True,
    )


CLOUD_FIELDS = [
    PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
    for f in VOXEL_CLOUD_FIELDS
]


@dataclass
class Camera:
    """One camera namespace: its topics, extrinsics, latest intrinsics and colour/depth matcher."""

    index: int
    namespace: str
    topics: dict[str, str]
    T_base_optical: np.ndarray
    matcher: StampMatcher
    info: CameraIntrinsics | None = None
    info_error: FrameError | None = None
    subscriptions: list = field(default_factory=list)


PARAMETERS: dict[str, tuple[Any, str]] = {
    'cameras': (
        [CAMERA_NAMESPACE],
        'camera namespaces to fuse (realsense2_camera: /camera/camera)',
    ),
    'calibration_files': (
        Parameter.Type.STRING_ARRAY,
        'one extrinsics YAML per camera, same order as cameras '
        '(docs/interfaces.md, "Camera calibration file")',
    ),
    'color_topic': ('color/image_raw', 'colour image topic under each namespace (rgb8, bgr8, ...)'),
    'depth_topic': (
        'aligned_depth_to_color/image_raw',
        'depth aligned to colour under each namespace (16UC1 mm or 32FC1 m)',
    ),
    'camera_info_topic': ('color/camera_info', 'CameraInfo of the colour stream'),
    'output_topic': (VOXELS, 'sensor_msgs/PointCloud2 of occupied cells, in link_base'),
    'scene_bounds': (
        [0.2, -0.5, 0.0, 1.2, 0.5, 1.0],
        '[xmin, ymin, zmin, xmax, ymax, zmax] of the grid in link_base (m)',
    ),
    'grid_size': (100, 'cells per axis'),
    'min_depth': (0.1, 'nearest depth (m, optical z) that makes a point'),
    'max_depth': (3.0, 'farthest depth (m) that makes a point'),
    'pair_tolerance': (0.01, 'colour and depth stamps pair when within this (s)'),
    'sync_tolerance': (0.02, 'with several cameras: their pairs fuse when within this (s)'),
    'max_rate': (0.0, 'most clouds per second of stamp time (0 = every paired frame)'),
    'input_reliability': (
        'best_effort',
        "camera subscriptions: 'best_effort' (matches both "
        "reliable and best-effort publishers) or 'reliable'",
    ),
    'queue_depth': (5, 'camera subscription history depth'),
    'max_image_pixels': (
        4_194_304,
        'larger colour or depth images are refused when they arrive '
        '(memory: 8 queued per stream, 22 B per pixel of cached rays)',
    ),
    'diagnostics_period': (1.0, 'seconds between /diagnostics messages'),
    'log_throttle': (5.0, 'seconds between repeated log lines of one problem on one topic'),
}


class VoxelizerNode(Node):
    """Subscribes each camera's colour, aligned depth and CameraInfo; publishes the voxel cloud."""

    def __init__(self) -> None:
        super().__init__('voxelizer')
        self._configure()

    def _configure(self) -> None:
        p = declare_parameters(self, PARAMETERS)
        cameras = list(p['cameras'])
        files = list(p['calibration_files'])
        if not cameras:
            raise StartupError('parameter cameras is empty: give at least one camera namespace')
        if len(files) != len(cameras):
            raise StartupError(
                f'calibration_files has {len(files)} entries for {len(cameras)} '
                f'cameras {cameras}: give one extrinsics YAML per camera'
            )
        try:
            self.spec = VoxelGridSpec(tuple(p['scene_bounds']), p['grid_size'])
            self.voxelizer = Voxelizer(self.spec, p['min_depth'], p['max_depth'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if len(set(cameras)) != len(cameras) or not all(cameras):
            raise StartupError(f'cameras must be distinct namespaces, got {cameras}')
        check_ranges(
            p,
            (
                ('pair_tolerance', p['pair_tolerance'] >= 0),
                ('sync_tolerance', p['sync_tolerance'] >= 0),
                ('max_rate', p['max_rate'] >= 0),
                ('queue_depth', p['queue_depth'] >= 1),
                ('max_image_pixels', p['max_image_pixels'] >= 1),
                ('diagnostics_period', p['diagnostics_period'] > 0),
                ('log_throttle', p['log_throttle'] >= 0),
            ),
        )
        if p['input_reliability'] not in ('best_effort', 'reliable'):
            raise StartupError(
                f"input_reliability must be 'best_effort' or 'reliable', got "
                f'{p["input_reliability"]!r}'
            )
        self.params = p
        self.stats = VoxelizerStats()
        # Last line of defence behind the input checks: an unforeseen exception is logged with
        # the topic and the node keeps running.
        self.guard = CallbackGuard(self.get_logger().error, p['log_throttle'])
        g = self.guard.wrap
        self.throttle = LogThrottle(p['log_throttle'])
        self.limiter = RateLimiter(p['max_rate'])
        self.cameras: list[Camera] = []
        for index, (namespace, path) in enumerate(zip(cameras, files)):
            try:
                T = load_camera_extrinsics(path)
            except CalibrationError as exc:
                raise StartupError(f'camera {namespace}: {exc}') from None
            topics = {
                source: f'{namespace.rstrip("/")}/{p[param].lstrip("/")}'
                for source, param in (
                    ('color', 'color_topic'),
                    ('depth', 'depth_topic'),
                    ('camera_info', 'camera_info_topic'),
                )
            }
            matcher = StampMatcher(2, int(p['pair_tolerance'] * 1e9))
            self.cameras.append(Camera(index, namespace, topics, T, matcher))
        self.camera_sync = StampMatcher(len(self.cameras), int(p['sync_tolerance'] * 1e9))

        reliability = (
            ReliabilityPolicy.BEST_EFFORT
            if p['input_reliability'] == 'best_effort'
            else ReliabilityPolicy.RELIABLE
        )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=p['queue_depth'],
            reliability=reliability,
            durability=DurabilityPolicy.VOLATILE,
        )
        for cam in self.cameras:
            # CameraInfo first: the executor serves ready subscriptions in creation order, so
            # an info that arrives with its frame is taken before the images that need it.
            cam.subscriptions = [
                self.create_subscription(
                    CameraInfo,
                    cam.topics['camera_info'],
                    g(cam.topics['camera_info'], lambda m, c=cam: self._on_info(c, m)),
                    qos,
                ),
                self.create_subscription(
                    Image,
                    cam.topics['color'],
                    g(cam.topics['color'], lambda m, c=cam: self._on_image(c, COLOR, m)),
                    qos,
                ),
                self.create_subscription(
                    Image,
                    cam.topics['depth'],
                    g(cam.topics['depth'], lambda m, c=cam: self._on_image(c, DEPTH, m)),
                    qos,
                ),
            ]
        out_qos = reliable(depth=2)
        self.publisher = self.create_publisher(PointCloud2, p['output_topic'], out_qos)
        self.diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.create_timer(
            p['diagnostics_period'], g('diagnostics timer', self._publish_diagnostics)
        )
        self.get_logger().info(
            f'voxelizing {", ".join(c.namespace for c in self.cameras)} into '
            f'{self.spec.grid_size}^3 '
            f'cells in {list(self.spec.bounds)} -> {p["output_topic"]}'
        )

    # -- inputs ---------------------------------------------------------------------------
    def _on_info(self, cam: Camera, msg: CameraInfo) -> None:
        self.stats.received(cam.topics['camera_info'])
        try:
            cam.info, cam.info_error = camera_intrinsics(msg), None
        except FrameError as exc:
            cam.info, cam.info_error = None, exc
            self._report(cam, exc, count=False)

    def _on_image(self, cam: Camera, stream: int, msg: Image) -> None:
        source = 'color' if stream == COLOR else 'depth'
        self.stats.received(cam.topics[source])
        try:
            # Checked before the frame is queued for pairing: nothing too big is held.
            check_image_size(
                msg.height,
                msg.width,
                len(msg.data),
                self.params['max_image_pixels'],
                source,
                msg.encoding[:32],
            )
            if not 0 <= msg.header.stamp.nanosec < 1_000_000_000:
                raise FrameError(
                    source,
                    'stamp',
                    f'header.stamp.nanosec {msg.header.stamp.nanosec} is not below 1e9',
                )
        except FrameError as exc:
            self._report(cam, exc)
            return
        matched = self._push(
            cam.matcher,
            stream,
            stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec),
            msg,
            ('unpaired_color', 'unpaired_depth'),
        )
        if matched is None:
            return
        stamps, (color, depth) = matched
        if len(self.cameras) == 1:
            self._process([(cam, color, depth)])
            return
        reasons = ['unsynchronised'] * len(self.cameras)
        fused = self._push(self.camera_sync, cam.index, stamps[COLOR], (color, depth), reasons)
        if fused is not None:
            self._process([(c, *pair) for c, pair in zip(self.cameras, fused[1])])

    def _push(
        self, matcher: StampMatcher, stream: int, stamp: int, item: Any, reasons: Any
    ) -> tuple | None:
        before = list(matcher.dropped)
        matched = matcher.push(stream, stamp, item)
        for s, (old, new) in enumerate(zip(before, matcher.dropped)):
            self.stats.drop(reasons[s], new - old)
        return matched

    # -- processing -----------------------------------------------------------------------
    def _process(self, items: list[tuple[Camera, Image, Image]]) -> None:
        stamp = items[0][1].header.stamp
        if not self.limiter.allow(stamp_ns(stamp.sec, stamp.nanosec)):
            self.stats.drop('rate_limited')
            return
        start = time.perf_counter()
        frames = []
        for cam, color, depth in items:
            try:
                if cam.info is None:
                    raise cam.info_error or FrameError(
                        'camera_info', 'missing', 'no CameraInfo received yet'
                    )
                try:
                    frames.append(
                        camera_frame(color, depth, cam.info, cam.T_base_optical, cam.namespace)
                    )
                except FrameError:
                    raise
                except ValueError as exc:  # CameraFrame's own checks
                    raise FrameError('color', 'invalid', str(exc)) from None
            except FrameError as exc:
                self._report(cam, exc)
                return
        sparse = self.voxelizer.voxelize(frames)
        self.publisher.publish(
            cloud_message(sparse, self.spec, Header(stamp=stamp, frame_id=FRAME_ID))
        )
        self.stats.published(time.perf_counter() - start, len(sparse))

    def _report(self, cam: Camera, exc: FrameError, count: bool = True) -> None:
        """Count a dropped frame and log the problem, throttled per (topic, problem)."""
        topic = cam.topics[exc.source]
        text = f'{topic}: {exc}'
        if count:
            self.stats.drop(f'bad_{exc.source}', error=text)
        held = self.throttle.check((topic, exc.kind), time.monotonic())
        if held is not None:
            more = f' ({held} more since the last report)' if held else ''
            self.get_logger().error(
                f'{text}; nothing published for this frame{more}' if count else f'{text}{more}'
            )

    def _publish_diagnostics(self) -> None:
        p = self.params
        extra = {
            'scene_bounds': str(list(self.spec.bounds)),
            'grid_size': str(self.spec.grid_size),
            'min_depth': str(p['min_depth']),
            'max_depth': str(p['max_depth']),
            'frame_id': FRAME_ID,
            'cameras': ' '.join(c.namespace for c in self.cameras),
            'cloud_fields': ' '.join(f.name for f in VOXEL_CLOUD_FIELDS),
            'memory_bytes': str(self.voxelizer.nbytes),
            'max_image_pixels': str(p['max_image_pixels']),
            'callback_errors': str(self.guard.total),
        }
        level, message, values = self.stats.report(extra)
        status = DiagnosticStatus(
            level=bytes([level]),
            name=f'voxelizer: {p["output_topic"]}',
            message=message,
            hardware_id=','.join(c.namespace for c in self.cameras),
            values=[KeyValue(key=k, value=v) for k, v in values],
        )
        self.diagnostics.publish(
            DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()), status=[status])
        )


def main(args: list[str] | None = None) -> int:
    """`ros2 run gnfactor_perception voxelizer`; exits 1 on a bad parameter or calibration file."""
    return run_node(VoxelizerNode, 'voxelizer', args)


if __name__ == '__main__':
    sys.exit(main())
