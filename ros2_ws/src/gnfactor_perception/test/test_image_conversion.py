"""Image and CameraInfo buffers to numpy: conversions and the errors for bad input."""

from types import SimpleNamespace

import numpy as np
import pytest

from gnfactor_perception.image_conversion import (
    CameraIntrinsics,
    FrameError,
    camera_frame,
    camera_intrinsics,
    color_image,
    depth_image_metres,
    intrinsics,
)
from gnfactor_perception.synthetic import pinhole

RGB = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)


def image(array, encoding, pad=0, bigendian=False):
    """Make a sensor_msgs/Image-like object holding `array` (H, W[, C]) with `pad` bytes per row."""
    h, w = array.shape[:2]
    a = array.astype(array.dtype.newbyteorder('>' if bigendian else '<'))
    rows = a.reshape(h, -1).view(np.uint8)
    data = np.zeros((h, rows.shape[1] + pad), np.uint8)
    data[:, : rows.shape[1]] = rows
    return SimpleNamespace(
        data=data.tobytes(),
        encoding=encoding,
        height=h,
        width=w,
        step=data.shape[1],
        is_bigendian=int(bigendian),
    )


def convert_color(msg):
    return color_image(msg.data, msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian)


def convert_depth(msg):
    return depth_image_metres(
        msg.data, msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian
    )


@pytest.mark.parametrize(
    'encoding, source',
    [
        ('rgb8', RGB),
        ('bgr8', RGB[:, :, ::-1]),
        ('rgba8', np.dstack([RGB, np.full((2, 3), 255, np.uint8)])),
        ('bgra8', np.dstack([RGB[:, :, ::-1], np.zeros((2, 3), np.uint8)])),
    ],
)
@pytest.mark.parametrize('pad', [0, 5])
def test_colour_encodings_become_rgb(encoding, source, pad):
    out = convert_color(image(np.ascontiguousarray(source), encoding, pad))
    assert out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, RGB)


def test_rgb8_without_padding_is_not_copied():
    buffer = bytearray(RGB.tobytes())
    out = color_image(buffer, 'rgb8', 2, 3, 9)
    buffer[0] = 200
    assert out[0, 0, 0] == 200


def test_depth_16uc1_millimetres_and_32fc1_metres():
    mm = np.array([[0, 1, 1000], [1234, 65535, 400]], np.uint16)
    for bigendian in (False, True):
        out = convert_depth(image(mm, '16UC1', pad=2, bigendian=bigendian))
        assert out.dtype == np.float32 and out.shape == (2, 3)
        np.testing.assert_array_equal(out, mm.astype(np.float32) * np.float32(0.001))
        assert out[0, 0] == 0.0
    m = np.array([[0.5, np.nan, np.inf], [0.0, 2.25, 1e-3]], np.float32)
    np.testing.assert_array_equal(convert_depth(image(m, '32FC1', pad=4)), m)


@pytest.mark.parametrize(
    'convert, msg, kind, text',
    [
        (convert_color, image(RGB, 'yuv422'), 'encoding', "unsupported colour encoding 'yuv422'"),
        (
            convert_depth,
            image(RGB[:, :, 0], 'mono8'),
            'encoding',
            "unsupported depth encoding 'mono8'",
        ),
        (
            convert_color,
            SimpleNamespace(
                data=b'\0' * 17, encoding='rgb8', height=2, width=3, step=9, is_bigendian=0
            ),
            'data_length',
            'data has 17 bytes but height',
        ),
        (
            convert_depth,
            SimpleNamespace(
                data=b'\0' * 12, encoding='16UC1', height=2, width=3, step=4, is_bigendian=0
            ),
            'step',
            'step 4 is shorter than one 16UC1',
        ),
        (
            convert_color,
            SimpleNamespace(data=b'', encoding='rgb8', height=0, width=3, step=9, is_bigendian=0),
            'empty',
            'no pixels',
        ),
    ],
)
def test_bad_images_raise_frame_errors(convert, msg, kind, text):
    with pytest.raises(FrameError, match=text) as info:
        convert(msg)
    assert info.value.kind == kind
    assert info.value.source == ('color' if convert is convert_color else 'depth')


def test_intrinsics_checks_camera_info():
    K = pinhole(640, 480, 600.0)
    np.testing.assert_array_equal(intrinsics(K.ravel().tolist()), K)
    info = camera_intrinsics(SimpleNamespace(k=K.ravel(), width=640, height=480))
    assert (info.width, info.height) == (640, 480)
    for k, kind in [
        (np.zeros(9), 'zero_focal'),
        (np.ones(8), 'k_size'),
        (np.r_[K.ravel()[:8], np.nan], 'k_invalid'),
        (np.r_[K.ravel()[:6], 1.0, 0.0, 1.0], 'k_invalid'),
    ]:
        with pytest.raises(FrameError) as err:
            intrinsics(k)
        assert err.value.kind == kind and err.value.source == 'camera_info'
    with pytest.raises(FrameError, match='focal length'):
        intrinsics(np.diag([0.0, 0.0, 1.0]).ravel())


def test_camera_frame_from_messages_checks_sizes():
    K = pinhole(3, 2, 2.0)
    depth = image(np.full((2, 3), 500, np.uint16), '16UC1')
    frame = camera_frame(image(RGB, 'rgb8'), depth, CameraIntrinsics(K, 3, 2), np.eye(4), 'cam')
    np.testing.assert_array_equal(frame.rgb, RGB)
    np.testing.assert_allclose(frame.depth, 0.5)
    small = image(np.full((1, 3), 500, np.uint16), '16UC1')
    with pytest.raises(FrameError, match='depth image is 3x1 but the colour image is 3x2') as err:
        camera_frame(image(RGB, 'rgb8'), small, CameraIntrinsics(K, 3, 2), np.eye(4))
    assert (err.value.source, err.value.kind) == ('depth', 'size_mismatch')
    with pytest.raises(FrameError, match='camera_info is for 640x480') as err:
        camera_frame(image(RGB, 'rgb8'), depth, CameraIntrinsics(K, 640, 480), np.eye(4))
    assert err.value.source == 'camera_info'
    # A CameraInfo that states no size (0 x 0) is accepted.
    camera_frame(image(RGB, 'rgb8'), depth, CameraIntrinsics(K, 0, 0), np.eye(4))


def test_images_too_big_to_queue_are_refused():
    from gnfactor_perception.image_conversion import check_image_size

    check_image_size(480, 640, 640 * 480 * 3, 640 * 480, 'color', 'rgb8')
    with pytest.raises(
        FrameError, match='rgb8 image is 641x480 = 307680 pixels, more than max_image_pixels'
    ) as info:
        check_image_size(480, 641, 0, 640 * 480, 'color', 'rgb8')
    assert (info.value.source, info.value.kind) == ('color', 'too_large')
    with pytest.raises(
        FrameError, match='data has 2457601 bytes, more than 8 \\* max_image_pixels'
    ):
        check_image_size(1, 1, 8 * 640 * 480 + 1, 640 * 480, 'depth', '16UC1')
