"""Camera extrinsics files: the documented format, round trip and clear errors."""

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from gnfactor_perception.calibration import (
    CalibrationError,
    load_camera_extrinsics,
    save_camera_extrinsics,
)


def test_save_writes_the_documented_format_and_load_reads_it(tmp_path):
    path = tmp_path / 'cam.yaml'
    q = Rotation.from_euler('xyz', [-2.0, 0.1, 1.2]).as_quat()
    save_camera_extrinsics(path, [1.2, -0.1, 0.8], q)
    data = yaml.safe_load(path.read_text())
    assert list(data) == ['parent_frame', 'child_frame', 'translation', 'rotation_xyzw']
    assert data['parent_frame'] == 'link_base'
    assert data['child_frame'] == 'camera_color_optical_frame'
    T = load_camera_extrinsics(str(path))
    np.testing.assert_allclose(T[:3, 3], [1.2, -0.1, 0.8])
    np.testing.assert_allclose(T[:3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    assert [p.name for p in tmp_path.iterdir()] == ['cam.yaml']  # no temporary left


def test_near_unit_quaternion_is_normalised(tmp_path):
    path = tmp_path / 'cam.yaml'
    path.write_text('translation: [0, 0, 1]\nrotation_xyzw: [0.7071, 0, 0, 0.7071]\n')
    T = load_camera_extrinsics(path)
    np.testing.assert_allclose(
        T[:3, :3], Rotation.from_euler('x', 90, degrees=True).as_matrix(), atol=1e-9
    )


@pytest.mark.parametrize(
    'text, message',
    [
        (None, 'does not exist'),
        ('translation: [0, 0\n', 'cannot be read as YAML'),
        ('- 1\n- 2\n', 'expected a mapping'),
        (
            'parent_frame: world\ntranslation: [0, 0, 0]\nrotation_xyzw: [0, 0, 0, 1]\n',
            'parent_frame must be link_base',
        ),
        (
            'child_frame: 3\ntranslation: [0, 0, 0]\nrotation_xyzw: [0, 0, 0, 1]\n',
            'child_frame must',
        ),
        ('rotation_xyzw: [0, 0, 0, 1]\n', 'missing translation'),
        ('translation: [0, 0]\nrotation_xyzw: [0, 0, 0, 1]\n', 'translation must be 3 finite'),
        (
            'translation: [0, .nan, 0]\nrotation_xyzw: [0, 0, 0, 1]\n',
            'translation must be 3 finite',
        ),
        ('translation: [0, 0, 0]\nrotation_xyzw: [0, 0, 0, 2]\n', 'has norm 2.000000'),
        ('translation: [0, 0, 0]\nrotation_xyzw: [a, b, c, d]\n', 'rotation_xyzw must be 4 finite'),
    ],
)
def test_bad_files_say_what_is_wrong(tmp_path, text, message):
    path = tmp_path / 'cam.yaml'
    if text is not None:
        path.write_text(text)
    with pytest.raises(CalibrationError, match=message) as err:
        load_camera_extrinsics(path)
    assert str(path) in str(err.value)


def test_save_refuses_a_bad_pose_and_writes_nothing(tmp_path):
    with pytest.raises(CalibrationError, match='unit quaternion'):
        save_camera_extrinsics(tmp_path / 'cam.yaml', [0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(CalibrationError, match='translation'):
        save_camera_extrinsics(tmp_path / 'cam.yaml', [0, 0], [0, 0, 0, 1])
    assert list(tmp_path.iterdir()) == []
