import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gnfactor_policy.action import (
    bins_to_quaternion,
    decode_keyframe,
    encode_keyframe,
    flat_index,
    index_to_position,
    position_to_index,
    quaternion_to_bins,
    refine_position,
    time_feature,
    unflatten_index,
)

B = [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]


def test_translation_round_trip_to_cell_centre():
    rng = np.random.default_rng(0)
    p = rng.uniform(B[:3], B[3:], (500, 3))
    idx = position_to_index(p, B, 100)
    c = index_to_position(idx, B, 100)
    assert np.all(np.abs(c - p) <= 0.005 + 1e-12)
    assert np.array_equal(position_to_index(c, B, 100), idx)
    assert np.array_equal(unflatten_index(flat_index(idx, 100), 100), idx)
    # i goes with x: moving along x changes only the first index.
    a = position_to_index([0.255, 0.0, 0.5], B, 100)
    b = position_to_index([0.265, 0.0, 0.5], B, 100)
    assert b[0] == a[0] + 1 and b[1] == a[1] and b[2] == a[2]
    assert np.array_equal(position_to_index([5.0, -5.0, 0.5], B, 100), [99, 0, 50])


def test_every_bin_round_trips():
    # Pitch strictly inside (-90, 90) degrees: Euler xyz is unique, bins round-trip exactly.
    grid = np.stack(
        np.meshgrid(np.arange(72), [19, 30, 36, 53], np.arange(72), indexing='ij'), -1
    ).reshape(-1, 3)
    q = bins_to_quaternion(grid)
    assert np.all(q[:, 3] >= 0)
    assert np.array_equal(quaternion_to_bins(q), grid)
    # |pitch| > 90: another Euler triple names the same rotation; re-encoding keeps the rotation.
    other = np.stack(
        np.meshgrid(np.arange(0, 72, 5), [5, 60], np.arange(0, 72, 5), indexing='ij'), -1
    ).reshape(-1, 3)
    q2 = bins_to_quaternion(other)
    back = bins_to_quaternion(quaternion_to_bins(q2))
    assert (Rotation.from_quat(back).inv() * Rotation.from_quat(q2)).magnitude().max() < 1e-6


def test_wrap_at_180_and_quaternion_sign():
    q180 = Rotation.from_euler('xyz', [180.0, 0.0, 0.0], degrees=True).as_quat()
    qm = Rotation.from_euler('xyz', [-179.9, 0.0, 0.0], degrees=True).as_quat()
    assert quaternion_to_bins(q180)[0] == 0 and quaternion_to_bins(qm)[0] == 0
    q = Rotation.from_euler('xyz', [30, -40, 100], degrees=True).as_quat()
    assert np.array_equal(quaternion_to_bins(q), quaternion_to_bins(-q))
    back = bins_to_quaternion(quaternion_to_bins(-q))
    assert back[3] >= 0
    assert Rotation.from_quat(back).inv() * Rotation.from_quat(q) is not None
    assert (Rotation.from_quat(back).inv() * Rotation.from_quat(q)).magnitude() < np.deg2rad(1e-6)
    with pytest.raises(ValueError):
        quaternion_to_bins([0, 0, 0, 0])


def test_random_orientations_decode_within_quantisation():
    q = Rotation.random(300, random_state=1).as_quat()
    back = bins_to_quaternion(quaternion_to_bins(q))
    err = (Rotation.from_quat(back).inv() * Rotation.from_quat(q)).magnitude()
    assert np.rad2deg(err.max()) <= 7.5 + 1e-6
    assert np.rad2deg(np.median(err)) < 4.0


def test_keyframe_encode_decode():
    q = Rotation.from_euler('xyz', [180, 0, 45], degrees=True).as_quat()
    t = encode_keyframe([0.703, 0.002, 0.304], q, True, False, B, 100)
    k = decode_keyframe(t, B, 100)
    assert np.allclose(k.position, [0.705, 0.005, 0.305])
    assert k.gripper_open and not k.ignore_collisions
    assert (Rotation.from_quat(k.quaternion).inv() * Rotation.from_quat(q)).magnitude() < 1e-6


def test_time_feature():
    assert time_feature(0, 25) == 1.0
    assert time_feature(24, 25) == -1.0
    assert time_feature(40, 25) == -1.0
    assert time_feature(12, 25) == pytest.approx(0.0)


def test_refined_translation_weighs_the_neighbours_and_stays_in_the_window():
    bounds, g = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0], 10  # 0.1 m cells
    probs = np.zeros((g, g, g))
    probs[4, 5, 5], probs[5, 5, 5], probs[9, 0, 0] = 0.3, 0.6, 0.1  # a far mode outside the window
    argmax = np.array([5, 5, 5])
    assert np.allclose(refine_position(probs, argmax, 0, bounds), [0.55, 0.55, 0.55])
    # Within one cell of the argmax: (0.3 * 0.45 + 0.6 * 0.55) / 0.9 on x; y and z unchanged.
    assert np.allclose(
        refine_position(probs, argmax, 1, bounds), [(0.3 * 0.45 + 0.6 * 0.55) / 0.9, 0.55, 0.55]
    )
    # At the grid's face the window is clipped, and the result stays inside the scene.
    edge = np.zeros((g, g, g))
    edge[9, 9, 9], edge[8, 9, 9] = 0.5, 0.5
    p = refine_position(edge, np.array([9, 9, 9]), 2, bounds)
    assert np.allclose(p, [0.9, 0.95, 0.95]) and np.all(p < 1.0)
    with pytest.raises(ValueError, match='radius'):
        refine_position(probs, argmax, -1, bounds)
