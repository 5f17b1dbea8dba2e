"""Pinocchio FK/IK of link_tcp: round trips, limits, the TCP offset and nearest solutions."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xarm_motion.kinematics import ArmKinematics

HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])


@pytest.fixture(scope='module')
def kin():
    return ArmKinematics()


def test_tcp_is_0172_beyond_gripper_base_along_tool_z(kin):
    # At home the tool points down: link_tcp is 0.172 m below xarm_gripper_base_link.
    import pinocchio as pin

    T = kin.fk(HOME)
    pin.framesForwardKinematics(kin.model, kin.data, HOME)
    base = kin.data.oMf[kin.model.getFrameId('xarm_gripper_base_link')]
    np.testing.assert_allclose(T[:3, 3], base.translation + 0.172 * base.rotation[:, 2], atol=1e-9)
    np.testing.assert_allclose(T[:3, 3], [0.35, 0.0, 0.30], atol=2e-4)


def test_ik_round_trip_on_1000_random_reachable_poses(kin):
    rng = np.random.default_rng(42)
    solved, pos_errors, rot_errors = 0, [], []
    for _ in range(1000):
        q = kin.random_configuration(rng)
        target = kin.fk(q)
        result = kin.solve(target, HOME)
        if not result.success:
            continue
        solved += 1
        assert np.all(result.q >= kin.lower - 1e-9) and np.all(result.q <= kin.upper + 1e-9)
        reached = kin.fk(result.q)
        pos_errors.append(np.linalg.norm(reached[:3, 3] - target[:3, 3]))
        rot_errors.append(
            np.degrees(Rotation.from_matrix(reached[:3, :3].T @ target[:3, :3]).magnitude())
        )
    assert solved >= 990, f'only {solved}/1000 solved'
    assert max(pos_errors) < 1e-3 and max(rot_errors) < 0.5


def test_warm_start_returns_the_nearest_solution(kin):
    q = HOME + np.array([0.3, 0.1, -0.2, 0.4, -0.3, 2.0])
    result = kin.solve(kin.fk(q), q + 0.05)
    assert result.success
    # joint6 has a +-2 pi range: a whole-turn equivalent must not be chosen over the near one.
    np.testing.assert_allclose(result.q, q, atol=1e-3)


def test_unreachable_pose_reports_failure_with_residual(kin):
    target = np.eye(4)
    target[:3, 3] = [1.5, 0.0, 0.3]
    result = kin.solve(target, HOME)
    assert not result.success
    assert result.position_error > 0.3


def test_unknown_joint_or_link_is_a_clear_error():
    with pytest.raises(ValueError, match='no joints'):
        ArmKinematics(arm_joints=('joint1', 'joint9'))
    with pytest.raises(ValueError, match='no link'):
        ArmKinematics(tcp_parent_link='gripper_that_is_not_there')
