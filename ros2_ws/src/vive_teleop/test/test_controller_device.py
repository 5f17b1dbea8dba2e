"""Replay device: CSV round trip, real-time replay, malformed files; calibration from strokes."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vive_teleop.calibrate_command import grip_strokes
from vive_teleop.controller_device import ReplayDevice, load_replay, save_replay
from vive_teleop.teleop_mapping import (
    ControllerSample,
    calibrate_rotation,
    load_vr_calibration,
    save_vr_calibration,
)


def make(t, xyz, grip=False, valid=True):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('y', 10 * t, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return ControllerSample(t, T, valid, True, grip, 0.3 * t, False, False)


def test_replay_round_trip_and_timing(tmp_path):
    samples = [make(0.1 * i, [0.01 * i, 1.0, -0.02 * i], grip=i > 2) for i in range(11)]
    path = tmp_path / 'hand.csv'
    save_replay(path, samples)
    loaded = load_replay(path)
    assert len(loaded) == 11
    for a, b in zip(samples, loaded):
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
        assert (a.grip, a.trigger) == (b.grip, pytest.approx(b.trigger))
    now = [100.0]
    device = ReplayDevice(path, clock=lambda: now[0])
    now[0] += 0.55
    np.testing.assert_allclose(device.read().pose[:3, 3], samples[5].pose[:3, 3])
    now[0] += 5.0
    assert device.finished
    np.testing.assert_allclose(device.read().pose[:3, 3], samples[-1].pose[:3, 3])
    device.restart()  # what `vive` does once teleop has subscribed
    assert not device.finished
    np.testing.assert_allclose(device.read().pose[:3, 3], samples[0].pose[:3, 3])
    now[0] += 0.25
    np.testing.assert_allclose(device.read().pose[:3, 3], samples[2].pose[:3, 3])


def test_malformed_replay_files_are_clear_errors(tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,x,y\n0,1,2\n')
    with pytest.raises(ValueError, match='lacks columns'):
        load_replay(bad)
    save_replay(bad, [make(0.0, [0, 0, 0])])
    bad.write_text(bad.read_text() + 'oops' + ',0' * 13 + '\n')
    with pytest.raises(ValueError, match='bad.csv:3'):
        load_replay(bad)
    with pytest.raises(ValueError, match='does not exist'):
        load_replay(tmp_path / 'missing.csv')


def test_two_grip_strokes_calibrate_the_rotation(tmp_path):
    R_true = Rotation.from_euler('z', 90, degrees=True) * Rotation.from_euler(
        'x', -90, degrees=True
    )
    R_vr_base = R_true.as_matrix().T
    samples, t = [], 0.0
    for axis in ([0.25, 0, 0], [0, 0.25, 0]):
        for k in range(11):
            t += 0.05
            samples.append(make(t, R_vr_base @ (np.array(axis) * k / 10), grip=k < 10))
    samples.insert(3, make(0.0, [np.nan, 0, 0], grip=True, valid=False))  # ignored
    strokes = grip_strokes(samples)
    assert len(strokes) == 2
    R = calibrate_rotation(*strokes)
    np.testing.assert_allclose(R, R_true.as_matrix(), atol=0.02)
    save_vr_calibration(tmp_path / 'vr.yaml', R)
    np.testing.assert_allclose(load_vr_calibration(tmp_path / 'vr.yaml'), R, atol=1e-9)
    (tmp_path / 'broken.yaml').write_text('rotation_xyzw: [0, 0, 0]\n')
    with pytest.raises(ValueError, match='unit quaternion'):
        load_vr_calibration(tmp_path / 'broken.yaml')
