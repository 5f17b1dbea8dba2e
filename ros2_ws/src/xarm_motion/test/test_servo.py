"""Servo core: continuous, limit-respecting following of a target stream, braking, refusals."""

import numpy as np
import pytest

from xarm_motion.kinematics import ArmKinematics
from xarm_motion.servo import ServoController, ServoRejected
from xarm_motion.trajectory_planning import JointLimits

HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])


@pytest.fixture(scope='module')
def kin():
    return ArmKinematics()


def test_following_a_stream_is_continuous_and_within_limits(kin):
    limits = JointLimits.uniform(6)
    servo = ServoController(kin, limits)
    servo.reset(HOME)
    start = kin.fk(HOME)
    previous = None
    for i in range(100):  # 1 s of targets at 100 Hz moving 20 cm along y
        now = i * 0.01
        target = start.copy()
        target[1, 3] += 0.2 * min(1.0, now / 0.5)
        p_before, v_before, _ = servo.commanded_state(now)
        traj = servo.follow(target, now)
        # Each update starts exactly where the previous one had the arm at this instant.
        np.testing.assert_allclose(traj.positions[0], p_before, atol=1e-9)
        np.testing.assert_allclose(traj.velocities[0], v_before, atol=1e-9)
        assert np.all(np.abs(traj.velocities) <= limits.max_velocity + 1e-6)
        assert np.all(np.abs(traj.accelerations) <= limits.max_acceleration + 1e-6)
        np.testing.assert_allclose(traj.velocities[-1], 0.0, atol=1e-9)  # each plan ends at rest
        previous = traj
    final = previous.positions[-1]
    np.testing.assert_allclose(kin.fk(final)[:3, 3], start[:3, 3] + [0, 0.2, 0], atol=1e-3)


def test_brake_comes_to_rest_within_limits(kin):
    limits = JointLimits.uniform(6)
    servo = ServoController(kin, limits)
    servo.reset(HOME)
    target = kin.fk(HOME)
    target[0, 3] += 0.1
    servo.follow(target, 0.0)
    _, v, _ = servo.commanded_state(0.15)
    assert np.max(np.abs(v)) > 0.1  # moving
    brake = servo.brake(0.15)
    np.testing.assert_allclose(brake.velocities[-1], 0.0, atol=1e-9)
    assert np.all(np.abs(brake.accelerations) <= limits.max_acceleration + 1e-6)
    assert brake.duration < 0.5


def test_jumps_and_unreachable_targets_are_refused(kin):
    servo = ServoController(kin, JointLimits.uniform(6), max_joint_jump=0.5)
    servo.reset(HOME)
    far = kin.fk(HOME + np.array([1.2, 0, 0, 0, 0, 0]))
    with pytest.raises(ServoRejected, match='joint jump'):
        servo.follow(far, 0.0)
    unreachable = np.eye(4)
    unreachable[:3, 3] = [1.5, 0, 0.3]
    with pytest.raises(ServoRejected, match='unreachable'):
        servo.follow(unreachable, 0.0)
    with pytest.raises(RuntimeError, match='reset'):
        ServoController(kin, JointLimits.uniform(6)).follow(far, 0.0)
