"""Frame mapping, clutch re-anchoring, dead-man behaviour and each bad-input case."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vive_teleop.teleop_mapping import (
    ButtonLatch,
    ControllerSample,
    TeleopConfig,
    TeleopMapper,
    calibrate_rotation,
)

# VR standing frame: x right, y up, z towards the operator. With the operator facing the
# robot's -x... use a concrete calibrated rotation: VR -z = robot +x, VR -x = robot +y, y = z.
R_BASE_VR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TCP = np.eye(4)
TCP[:3, :3] = np.diag([1.0, -1.0, -1.0])
TCP[:3, 3] = [0.35, 0.0, 0.30]


def pose(position, rotation=None):
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if rotation is None else rotation.as_matrix()
    T[:3, 3] = position
    return T


def sample(t, position, rotation=None, **kw):
    kw.setdefault('grip', True)
    return ControllerSample(t, pose(position, rotation), **kw)


@pytest.fixture
def mapper():
    return TeleopMapper(TeleopConfig(R_base_vr=R_BASE_VR))


def test_known_controller_motions_give_known_tcp_motions(mapper):
    start = np.array([0.2, 1.0, 0.5])
    assert mapper.update(sample(0.0, start), TCP).target is not None
    # 10 cm along VR -z = 10 cm along robot +x.
    out = mapper.update(sample(0.01, start + [0, 0, -0.04]), TCP)
    out = mapper.update(sample(0.02, start + [0, 0, -0.08]), TCP)
    out = mapper.update(sample(0.03, start + [0, 0, -0.10]), TCP)
    np.testing.assert_allclose(out.target[:3, 3], TCP[:3, 3] + [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(out.target[:3, :3], TCP[:3, :3], atol=1e-12)
    # Up in VR (y) is up for the robot (z); the rotation is unchanged.
    out = mapper.update(sample(0.04, start + [0, 0.03, -0.10]), TCP)
    np.testing.assert_allclose(out.target[:3, 3], TCP[:3, 3] + [0.1, 0, 0.03], atol=1e-12)


def test_controller_rotation_maps_through_the_calibration(mapper):
    start = np.array([0.0, 1.0, 0.0])
    mapper.update(sample(0.0, start), TCP)
    # Turning the hand 30 deg about VR up (y) = 30 deg about robot z, applied in link_base.
    out = mapper.update(sample(0.01, start, Rotation.from_euler('y', 30, degrees=True)), TCP)
    expected = Rotation.from_euler('z', 30, degrees=True).as_matrix() @ TCP[:3, :3]
    np.testing.assert_allclose(out.target[:3, :3], expected, atol=1e-12)
    np.testing.assert_allclose(out.target[:3, 3], TCP[:3, 3], atol=1e-12)


def test_clutch_release_and_regrab_reanchors_both_origins(mapper):
    mapper.update(sample(0.0, [0, 1, 0]), TCP)
    mapper.update(sample(0.01, [0, 1, -0.04]), TCP)
    # Released: no target (dead-man), the hand moves back freely.
    assert mapper.update(sample(0.02, [0, 1, -0.04], grip=False), TCP).target is None
    assert mapper.update(sample(0.03, [0, 1, 0.0], grip=False), TCP).target is None
    assert not mapper.engaged
    moved_tcp = TCP.copy()
    moved_tcp[:3, 3] += [0.04, 0, 0]
    # Re-grab: the target starts at the robot's current pose, not where the hand is.
    out = mapper.update(sample(0.04, [0, 1, 0.0]), moved_tcp)
    np.testing.assert_allclose(out.target, moved_tcp, atol=1e-12)
    out = mapper.update(sample(0.05, [0, 1, -0.02]), moved_tcp)
    np.testing.assert_allclose(out.target[:3, 3], moved_tcp[:3, 3] + [0.02, 0, 0], atol=1e-12)


def test_workspace_bound_clips_and_reports(mapper):
    mapper.update(sample(0.0, [0, 1, 0]), TCP)
    position = np.array([0, 1, 0.0])
    for i in range(30):  # walk 1.2 m towards robot +x in 4 cm steps
        position = position + [0, 0, -0.04]
        out = mapper.update(sample(0.01 * (i + 1), position), TCP)
    assert out.at_bound and out.target[0, 3] == pytest.approx(0.9)


@pytest.mark.parametrize(
    'bad, warning',
    [
        (dict(valid=False), 'tracking lost'),
        (dict(connected=False), 'disconnected'),
        ('nan', 'not a finite rigid transform'),
        ('jump', 'jumped'),
    ],
)
def test_bad_input_holds_and_never_jumps(mapper, bad, warning):
    mapper.update(sample(0.0, [0, 1, 0]), TCP)
    good = mapper.update(sample(0.01, [0, 1, -0.02]), TCP).target
    if bad == 'nan':
        s = sample(0.02, [np.nan, 1, 0])
    elif bad == 'jump':
        s = sample(0.02, [0, 1, -0.5])
    else:
        s = sample(0.02, [0, 1, -0.5], **bad)
    out = mapper.update(s, TCP)
    assert out.target is None and warning in out.warning
    # Tracking returns somewhere else: re-anchor there, the robot target does not jump.
    robot_now = good
    out = mapper.update(sample(0.03, [0.3, 1.2, -0.6]), robot_now)
    np.testing.assert_allclose(out.target, robot_now, atol=1e-12)


def test_buttons_are_edges_and_trigger_changes_are_reported_once(mapper):
    outs = [
        mapper.update(sample(0.01 * i, [0, 1, 0], keyframe_button=b, trigger=tr), TCP)
        for i, (b, tr) in enumerate([(False, 0.0), (True, 0.9), (True, 0.9), (False, 0.2)])
    ]
    assert [o.mark_keyframe for o in outs] == [False, True, False, False]
    assert [o.gripper_closed for o in outs] == [False, True, None, False]


def test_calibration_recovers_the_rotation():
    R_true = Rotation.from_euler('xyz', [85, 10, -40], degrees=True).as_matrix()
    R_vr_base = R_true.T
    x_motion = R_vr_base @ np.array([0.3, 0.0, 0.0]) + [0.005, -0.004, 0.002]
    y_motion = R_vr_base @ np.array([0.0, 0.25, 0.0]) + [-0.003, 0.002, 0.004]
    R = calibrate_rotation(x_motion, y_motion)
    assert Rotation.from_matrix(R.T @ R_true).magnitude() < np.radians(2)
    with pytest.raises(ValueError, match='parallel'):
        calibrate_rotation([0.3, 0, 0], [0.2, 0.001, 0])


def test_button_latch_keeps_presses_between_two_poses():
    latch = ButtonLatch(presses=(1, 2))
    for buttons in (
        [1, 0, 0, 1, 1],
        [1, 0, 1, 1, 1],
        [0, 0, 0, 1, 0],
    ):  # an episode press in between
        latch.add(buttons)
    # The press counts; grip, pose_valid and connected are the newest message's.
    assert latch.take() == [0, 0, 1, 1, 0]
    assert latch.take() == [0, 0, 0, 1, 0]  # no new message: the newest state, the press is used
    latch.add([0, 1, 0, 1, 1])
    assert latch.take() == [0, 1, 0, 1, 1]
    latch.add([0, 1, 0, 1, 1])  # still held: stays 1 (the mapper makes one edge of it)
    assert latch.take() == [0, 1, 0, 1, 1]
    latch.add([0, 0, 0, 1, 1])
    assert latch.take() == [0, 0, 0, 1, 1]


def test_controller_poses_are_checked():
    from vive_teleop.teleop_mapping import controller_pose

    pose = controller_pose([0.1, 1.0, 0.2], [0.0, 0.0, 0.0, 1.05])  # within 1 +- 0.1: normalised
    np.testing.assert_allclose(
        pose, [[1, 0, 0, 0.1], [0, 1, 0, 1.0], [0, 0, 1, 0.2], [0, 0, 0, 1]], atol=1e-12
    )
    for position, q, reason in [
        ([np.nan, 0, 0], [0, 0, 0, 1], 'NaN or infinite'),
        ([0, 0, 0], [0, 0, np.inf, 1], 'NaN or infinite'),
        ([0, 0, 0], [0, 0, 0, 0], 'norm 0, not within 1 \\+- 0.1'),
        ([0, 0, 0], [0, 0, 0, 5], 'norm 5, not within'),
    ]:
        with pytest.raises(ValueError, match=reason):
            controller_pose(position, q)


def test_joy_messages_are_checked():
    from vive_teleop.teleop_mapping import check_joy

    check_joy([0.3], [1, 0, 0, 1, 1])
    for axes, buttons, reason in [
        ([], [1, 0, 0, 1, 1], 'axes is empty'),
        ([0.3], [1, 0, 0], '3 buttons, expected 5'),
        ([np.nan], [1, 0, 0, 1, 1], 'NaN or infinite'),
        ([1.5], [1, 0, 0, 1, 1], 'trigger axis 1.5 is outside 0..1'),
        ([0.3], [1, 2, 0, 1, 1], r'buttons must be 0 or 1, got \[2\]'),
        ([0.0] * 100, [0] * 5, 'more than 64'),
    ]:
        with pytest.raises(ValueError, match=reason):
            check_joy(axes, buttons)


def test_only_the_arm_joints_of_a_joint_state_are_kept():
    from vive_teleop.teleop_mapping import arm_joint_positions

    arm = ['joint1', 'joint2']
    assert arm_joint_positions(['joint1', 'x', 'joint2'], [0.1, np.nan, 0.2], arm) == {
        'joint1': 0.1,
        'joint2': 0.2,
    }
    assert arm_joint_positions([f'other{i}' for i in range(1000)], [0.0] * 1000, arm) == {}
    for names, positions, reason in [
        (['joint1'], [0.1, 0.2], 'name has 1 entries but position has 2'),
        (['joint1', 'joint1'], [0.1, 0.2], 'joint1 is named twice'),
        (['joint2'], [np.inf], 'joint2 position is inf'),
    ]:
        with pytest.raises(ValueError, match=reason):
            arm_joint_positions(names, positions, arm)


def test_hold_drops_the_anchor_so_the_next_sample_re_anchors():
    mapper = TeleopMapper(TeleopConfig())
    tcp = np.eye(4)
    tcp[:3, 3] = [0.4, 0.0, 0.3]
    first = np.eye(4)
    mapper.update(ControllerSample(0.0, first, grip=True), tcp)
    assert mapper.engaged
    mapper.hold()
    assert not mapper.engaged
    moved = np.eye(4)
    moved[:3, 3] = [0.3, 0.0, 0.0]  # 30 cm away: no jump check against a dropped pose
    out = mapper.update(ControllerSample(0.1, moved, grip=True), tcp)
    np.testing.assert_allclose(out.target, tcp)  # re-anchored: the target is the TCP, nothing jumps
