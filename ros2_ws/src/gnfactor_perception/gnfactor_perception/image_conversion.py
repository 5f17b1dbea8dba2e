"""sensor_msgs/Image and CameraInfo contents to numpy, validated (no ROS imports).

The functions take the raw fields (data, encoding, height, width, step, is_bigendian), so they
serve rclpy messages, rosbags-deserialised messages and plain buffers alike; every problem is a
`FrameError` (a ValueError) that says which input (`source`: color, depth, camera_info) is wrong
and how (`kind`, a short stable key for throttling logs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gnfactor_perception.voxelization import CameraFrame, validate_intrinsics

# encoding -> (dtype, channels, channel order as rgb indices)
COLOR_ENCODINGS = {
    'rgb8': (np.uint8, 3, (0, 1, 2)),
    'bgr8': (np.uint8, 3, (2, 1, 0)),
    'rgba8': (np.uint8, 4, (0, 1, 2)),
    'bgra8': (np.uint8, 4, (2, 1, 0)),
}
# encoding -> (dtype, metres per unit); realsense publishes 16UC1 millimetres, 0 = no depth.
DEPTH_ENCODINGS = {
    '16UC1': (np.uint16, 0.001),
    '32FC1': (np.float32, 1.0),
}


class FrameError(ValueError):
    """Bad camera input: `source` is color, depth or camera_info; `kind` a short problem key."""

    def __init__(self, source: str, kind: str, message: str) -> None:
        super().__init__(message)
        self.source = source
        self.kind = kind


# Bytes per pixel of max_pixels a message may carry at most (rgba8 and 32FC1 need 4; the rest
# is slack for row padding): a bigger buffer is refused before it is queued.
MAX_BYTES_PER_PIXEL = 8


def check_image_size(
    height: int, width: int, data_bytes: int, max_pixels: int, source: str, encoding: str = 'image'
) -> None:
    """Refuse an image too big to queue (FrameError kind 'too_large').

    Too big: more than `max_pixels` pixels, or a buffer larger than MAX_BYTES_PER_PIXEL *
    max_pixels.
    """
    pixels = int(height) * int(width)
    if pixels > max_pixels:
        raise FrameError(
            source,
            'too_large',
            f'{encoding} image is {width}x{height} = {pixels} '
            f'pixels, more than max_image_pixels ({max_pixels})',
        )
    if data_bytes > MAX_BYTES_PER_PIXEL * max_pixels:
        raise FrameError(
            source,
            'too_large',
            f'{encoding} image data has {data_bytes} bytes, more '
            f'than {MAX_BYTES_PER_PIXEL} * max_image_pixels ({max_pixels})',
        )


def image_array(
    data: Any,
    encoding: str,
    height: int,
    width: int,
    step: int,
    is_bigendian: bool,
    dtype: Any,
    channels: int,
    source: str,
) -> np.ndarray:
    """Return a (height, width, channels) view of an image buffer after checking its layout.

    Raises FrameError when the size fields are zero, the step is shorter than a row, or the
    buffer length is not height * step.
    """
    if height <= 0 or width <= 0:
        raise FrameError(source, 'empty', f'{encoding} image is {width}x{height}: no pixels')
    dt = np.dtype(dtype).newbyteorder('>' if is_bigendian else '<')
    row = width * channels * dt.itemsize
    if step < row:
        raise FrameError(
            source,
            'step',
            f'step {step} is shorter than one {encoding} row of {width} pixels ({row} bytes)',
        )
    buffer = np.frombuffer(data, dtype=np.uint8)
    if buffer.size != height * step:
        raise FrameError(
            source,
            'data_length',
            f'data has {buffer.size} bytes but height * step = {height} * {step} = {height * step}',
        )
    return np.ndarray(
        (height, width, channels),
        dtype=dt,
        buffer=buffer,
        strides=(step, channels * dt.itemsize, dt.itemsize),
    )


def color_image(
    data: Any, encoding: str, height: int, width: int, step: int, is_bigendian: bool = False
) -> np.ndarray:
    """RGB uint8 (H, W, 3) C-contiguous from an rgb8 / bgr8 / rgba8 / bgra8 image.

    rgb8 with step == 3 * width is returned without a copy (a view of `data`).
    """
    if encoding not in COLOR_ENCODINGS:
        raise FrameError(
            'color',
            'encoding',
            f'unsupported colour encoding {encoding!r} (supported: {", ".join(COLOR_ENCODINGS)})',
        )
    dtype, channels, order = COLOR_ENCODINGS[encoding]
    image = image_array(data, encoding, height, width, step, is_bigendian, dtype, channels, 'color')
    if channels == 3 and order == (0, 1, 2):
        return np.ascontiguousarray(image)
    return np.ascontiguousarray(image[:, :, list(order)])


def depth_image_metres(
    data: Any, encoding: str, height: int, width: int, step: int, is_bigendian: bool = False
) -> np.ndarray:
    """Depth float32 (H, W) in metres (optical z) from a 16UC1 (mm) or 32FC1 (m) image.

    16UC1 is multiplied by 0.001 in float32; 0 stays 0 (no depth), as do NaN / inf in 32FC1.
    """
    if encoding not in DEPTH_ENCODINGS:
        raise FrameError(
            'depth',
            'encoding',
            f'unsupported depth encoding {encoding!r} (supported: {", ".join(DEPTH_ENCODINGS)})',
        )
    dtype, scale = DEPTH_ENCODINGS[encoding]
    image = image_array(data, encoding, height, width, step, is_bigendian, dtype, 1, 'depth')[
        :, :, 0
    ]
    if scale == 1.0:
        return np.ascontiguousarray(image, dtype=np.float32)
    metres = image.astype(np.float32)
    metres *= np.float32(scale)
    return metres


def intrinsics(k: Any) -> np.ndarray:
    """K (3x3 float64, pixels) from CameraInfo.k (row-major 9 values), checked.

    Raises FrameError(source='camera_info', kind 'k_size', 'zero_focal' or 'k_invalid').
    """
    K = np.asarray(k, dtype=np.float64)
    if K.size != 9:
        raise FrameError('camera_info', 'k_size', f'k has {K.size} values, expected 9')
    K = K.reshape(3, 3)
    try:
        validate_intrinsics(K, 'CameraInfo.k')
    except ValueError as exc:
        focal_ok = bool(K[0, 0] > 0 and K[1, 1] > 0)
        kind = 'zero_focal' if np.all(np.isfinite(K)) and not focal_ok else 'k_invalid'
        raise FrameError('camera_info', kind, str(exc)) from None
    return K


@dataclass(frozen=True)
class CameraIntrinsics:
    """A CameraInfo reduced to what the voxelizer uses: K and the image size it states."""

    K: np.ndarray
    width: int
    height: int


def camera_intrinsics(info: Any) -> CameraIntrinsics:
    """Return the checked intrinsics of a sensor_msgs/CameraInfo-like object (k, width, height).

    Distortion is ignored: realsense colour streams and the sim report none worth modelling
    at 1 cm cells.
    """
    K = intrinsics(info.k)
    return CameraIntrinsics(K, int(info.width), int(info.height))


def camera_frame(
    color: Any, depth: Any, info: CameraIntrinsics, T_base_optical: np.ndarray, name: str = 'camera'
) -> CameraFrame:
    """Return a CameraFrame from sensor_msgs/Image-like colour and aligned depth messages.

    The depth image must have the colour image's size (aligned_depth_to_color has it by
    construction): no resize is applied, a mismatch is a FrameError.
    """
    rgb = color_image(
        color.data, color.encoding, color.height, color.width, color.step, bool(color.is_bigendian)
    )
    metres = depth_image_metres(
        depth.data, depth.encoding, depth.height, depth.width, depth.step, bool(depth.is_bigendian)
    )
    if metres.shape != rgb.shape[:2]:
        raise FrameError(
            'depth',
            'size_mismatch',
            f'depth image is {metres.shape[1]}x'
            f'{metres.shape[0]} but the colour image is {rgb.shape[1]}x'
            f'{rgb.shape[0]} (use aligned_depth_to_color; no resize is applied)',
        )
    if info.width and info.height and (info.width, info.height) != (rgb.shape[1], rgb.shape[0]):
        raise FrameError(
            'camera_info',
            'size',
            f'camera_info is for {info.width}x{info.height} '
            f'images but the colour image is {rgb.shape[1]}x{rgb.shape[0]}',
        )
    return CameraFrame(rgb, metres, info.K, T_base_optical, name)
