"""JointTrajectoryController semantics of the sim's trajectory follower."""
import numpy as np
import pytest

from xarm_sim_bridge.joint_trajectory_follower import (JointTrajectoryFollower, TrajectoryPoint,
                                                       TrajectoryRejected)

NAMES = ['a', 'b']


def follower():
    return JointTrajectoryFollower(NAMES, [0.0, 0.0])


def test_stamp_zero_starts_now_and_positions_only_is_linear():
    f = follower()
    f.set_trajectory(NAMES, [TrajectoryPoint(1.0, np.array([1.0, -2.0]))], 0.0, now=10.0,
                     current_positions=[0.0, 0.0])
    np.testing.assert_allclose(f.sample(10.5)[0], [0.5, -1.0])
    np.testing.assert_allclose(f.sample(10.5)[1], [1.0, -2.0])
    np.testing.assert_allclose(f.sample(12.0)[0], [1.0, -2.0])  # holds the last point


def test_future_stamp_waits_and_joint_order_is_mapped():
    f = follower()
    f.set_trajectory(['b', 'a'], [TrajectoryPoint(1.0, np.array([2.0, 1.0]))], 20.0, now=10.0,
                     current_positions=[0.0, 0.0])
    np.testing.assert_allclose(f.sample(15.0)[0], [0.0, 0.0])
    np.testing.assert_allclose(f.sample(20.5)[0], [0.5, 1.0])


def test_velocities_give_cubic_and_accelerations_quintic():
    f = follower()
    pts = [TrajectoryPoint(0.0, np.zeros(2), np.zeros(2)),
           TrajectoryPoint(1.0, np.ones(2), np.zeros(2))]
    f.set_trajectory(NAMES, pts, 0.0, now=0.0, current_positions=[0.0, 0.0])
    # Cubic with zero end velocities: p(t) = 3t^2 - 2t^3.
    np.testing.assert_allclose(f.sample(0.25)[0], [3 / 16 - 2 / 64] * 2)
    pts = [TrajectoryPoint(0.0, np.zeros(2), np.zeros(2), np.zeros(2)),
           TrajectoryPoint(1.0, np.ones(2), np.zeros(2), np.zeros(2))]
    f.set_trajectory(NAMES, pts, 0.0, now=0.0, current_positions=[0.0, 0.0])
    t = 0.25  # minimum-jerk quintic: 10t^3 - 15t^4 + 6t^5
    np.testing.assert_allclose(f.sample(t)[0], [10 * t**3 - 15 * t**4 + 6 * t**5] * 2)


def test_new_message_replaces_and_empty_message_holds():
    f = follower()
    f.set_trajectory(NAMES, [TrajectoryPoint(1.0, np.array([1.0, 1.0]))], 0.0, now=0.0,
                     current_positions=[0.0, 0.0])
    f.set_trajectory(NAMES, [TrajectoryPoint(1.0, np.array([-1.0, -1.0]))], 0.0, now=0.5,
                     current_positions=[0.5, 0.5])
    np.testing.assert_allclose(f.sample(1.0)[0], [-0.25, -0.25])  # from the state at 0.5 s
    f.set_trajectory(NAMES, [], 0.0, now=1.0, current_positions=[-0.2, -0.3])
    assert not f.active
    np.testing.assert_allclose(f.sample(5.0)[0], [-0.2, -0.3])


@pytest.mark.parametrize('names, points, match', [
    (['a', 'c'], [TrajectoryPoint(1.0, np.zeros(2))], 'unknown joints'),
    (['a'], [TrajectoryPoint(1.0, np.zeros(1))], 'must list all'),
    (NAMES, [TrajectoryPoint(1.0, np.zeros(3))], 'positions missing or of the wrong length'),
    (NAMES, [TrajectoryPoint(1.0, np.zeros(2)), TrajectoryPoint(1.0, np.ones(2))],
     'not increasing'),
    (NAMES, [TrajectoryPoint(1.0, np.array([np.nan, 0.0]))], 'non-finite'),
])
def test_bad_trajectories_are_refused(names, points, match):
    with pytest.raises(TrajectoryRejected, match=match):
        follower().set_trajectory(names, points, 0.0, 0.0, [0.0, 0.0])
