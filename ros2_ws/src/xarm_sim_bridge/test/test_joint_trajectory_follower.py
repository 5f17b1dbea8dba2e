"""JointTrajectoryController semantics of the sim's trajectory follower."""

import numpy as np
import pytest

from xarm_sim_bridge.joint_trajectory_follower import (
    JointTrajectoryFollower,
    TrajectoryPoint,
    TrajectoryRejected,
)

NAMES = ['a', 'b']


def follower():
    return JointTrajectoryFollower(NAMES, [0.0, 0.0])


def test_stamp_zero_starts_now_and_positions_only_is_linear():
    f = follower()
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([1.0, -2.0]))],
        0.0,
        now=10.0,
        current_positions=[0.0, 0.0],
    )
    np.testing.assert_allclose(f.sample(10.5)[0], [0.5, -1.0])
    np.testing.assert_allclose(f.sample(10.5)[1], [1.0, -2.0])
    np.testing.assert_allclose(f.sample(12.0)[0], [1.0, -2.0])  # holds the last point


def test_future_stamp_moves_from_receipt_and_joint_order_is_mapped():
    # Jazzy JTC: the state at receipt (10 s) is the point before the first point (21 s).
    f = follower()
    f.set_trajectory(
        ['b', 'a'],
        [TrajectoryPoint(1.0, np.array([2.0, 1.0]))],
        20.0,
        now=10.0,
        current_positions=[0.0, 0.0],
    )
    np.testing.assert_allclose(f.sample(9.0)[0], [0.0, 0.0])
    np.testing.assert_allclose(f.sample(15.5)[0], [0.5, 1.0])
    np.testing.assert_allclose(f.sample(21.5)[0], [1.0, 2.0])


def test_velocities_give_cubic_and_accelerations_quintic():
    f = follower()
    pts = [
        TrajectoryPoint(0.0, np.zeros(2), np.zeros(2)),
        TrajectoryPoint(1.0, np.ones(2), np.zeros(2)),
    ]
    f.set_trajectory(NAMES, pts, 0.0, now=0.0, current_positions=[0.0, 0.0])
    # Cubic with zero end velocities: p(t) = 3t^2 - 2t^3.
    np.testing.assert_allclose(f.sample(0.25)[0], [3 / 16 - 2 / 64] * 2)
    pts = [
        TrajectoryPoint(0.0, np.zeros(2), np.zeros(2), np.zeros(2)),
        TrajectoryPoint(1.0, np.ones(2), np.zeros(2), np.zeros(2)),
    ]
    f.set_trajectory(NAMES, pts, 0.0, now=0.0, current_positions=[0.0, 0.0])
    t = 0.25  # minimum-jerk quintic: 10t^3 - 15t^4 + 6t^5
    np.testing.assert_allclose(f.sample(t)[0], [10 * t**3 - 15 * t**4 + 6 * t**5] * 2)


def test_new_message_replaces_and_empty_message_holds():
    f = follower()
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([1.0, 1.0]))],
        0.0,
        now=0.0,
        current_positions=[0.0, 0.0],
    )
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([-1.0, -1.0]))],
        0.0,
        now=0.5,
        current_positions=[0.5, 0.5],
    )
    np.testing.assert_allclose(f.sample(1.0)[0], [-0.25, -0.25])  # from the state at 0.5 s

    f.hold([-0.2, -0.3])
    assert not f.active
    np.testing.assert_allclose(f.sample(5.0)[0], [-0.2, -0.3])


def test_empty_trajectory_is_refused_and_the_running_one_goes_on():
    # ROS 2's JTC drops it ("Empty trajectory received"); ROS 1's stopped the arm.
    f = follower()
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([1.0, 1.0]))],
        0.0,
        now=0.0,
        current_positions=[0.0, 0.0],
    )
    with pytest.raises(TrajectoryRejected, match='Empty trajectory received'):
        f.set_trajectory(NAMES, [], 0.0, now=0.5, current_positions=[0.5, 0.5])
    np.testing.assert_allclose(f.sample(1.0)[0], [1.0, 1.0])


def test_a_single_hold_point_at_time_zero_holds_at_once():
    # What the motion nodes send to stop: the controller's own set_hold_position message.
    f = follower()
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(2.0, np.array([1.0, 1.0]))],
        0.0,
        now=0.0,
        current_positions=[0.0, 0.0],
    )
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(0.0, np.array([0.4, 0.5]), np.zeros(2))],
        0.0,
        now=1.0,
        current_positions=[0.4, 0.5],
        current_velocities=[0.5, 0.5],
    )
    np.testing.assert_allclose(f.sample(1.0)[0], [0.4, 0.5])
    np.testing.assert_allclose(f.sample(3.0)[0], [0.4, 0.5])


def test_past_stamp_ending_in_the_future_is_sampled_at_the_clock():
    f = follower()
    pts = [TrajectoryPoint(1.0, np.array([1.0, 1.0])), TrajectoryPoint(3.0, np.array([3.0, 3.0]))]
    f.set_trajectory(NAMES, pts, 10.0, now=12.0, current_positions=[0.0, 0.0])
    np.testing.assert_allclose(f.sample(12.0)[0], [2.0, 2.0])  # the controller jumps there


def test_tolerances_hold_the_measured_position():
    f = JointTrajectoryFollower(
        NAMES, [0.0, 0.0], path_tolerance=1.0, goal_tolerance=0.01, goal_time=0.5
    )
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([2.0, 0.0]))],
        0.0,
        now=0.0,
        current_positions=[0.0, 0.0],
    )
    assert f.check_tolerances(0.5, [0.5, 0.0]) is None  # 0.5 rad behind: within 1.0
    assert 'state tolerance violation' in f.check_tolerances(0.9, [0.2, 0.0])
    assert not f.active
    np.testing.assert_allclose(f.sample(2.0)[0], [0.2, 0.0])
    f.set_trajectory(
        NAMES,
        [TrajectoryPoint(1.0, np.array([0.3, 0.0]))],
        0.0,
        now=2.0,
        current_positions=[0.2, 0.0],
    )
    assert f.check_tolerances(3.3, [0.25, 0.0]) is None  # within goal_time
    assert 'goal_time_tolerance' in f.check_tolerances(3.6, [0.25, 0.0])


P = TrajectoryPoint


@pytest.mark.parametrize(
    'names, points, stamp, match',
    [
        (['a', 'c'], [P(1.0, np.zeros(2))], 0.0, "Incoming joint c doesn't match"),
        (['a'], [P(1.0, np.zeros(1))], 0.0, "don't match the controller joints"),
        ([], [], 0.0, "don't match the controller joints"),
        (['a', 'a'], [P(1.0, np.zeros(2))], 0.0, 'name a joint twice'),
        (NAMES, [], 0.0, 'Empty trajectory received'),
        (NAMES, [P(1.0, np.zeros(3))], 0.0, r'joint_names size \(2\) and positions \(3\)'),
        (NAMES, [P(1.0, np.zeros(0))], 0.0, r'positions \(0\) at point #0'),
        (NAMES, [P(1.0, np.zeros(2), np.zeros(1))], 0.0, r'velocities \(1\)'),
        (NAMES, [P(1.0, np.zeros(2)), P(1.0, np.ones(2))], 0.0, 'not strictly increasing'),
        (NAMES, [P(1.0, np.array([np.nan, 0.0]))], 0.0, 'non-finite positions'),
        (NAMES, [P(1.0, np.zeros(2), np.array([0.0, np.nan]))], 0.0, 'non-finite velocities'),
        (
            NAMES,
            [P(1.0, np.zeros(2), np.zeros(2), np.array([np.inf, 0.0]))],
            0.0,
            'non-finite accelerations',
        ),
        (
            NAMES,
            [P(1.0, np.zeros(2), np.array([0.1, 0.0]))],
            0.0,
            'Velocity of last trajectory point of joint a is not zero',
        ),
        (NAMES, [P(1.0, np.zeros(2), effort=np.zeros(2))], 0.0, 'effort fields'),
        (NAMES, [P(1.0, np.zeros(2))], 5.0, 'ends in the past'),
        (NAMES, [P(1.0, np.array([0.0, 3.5]))], 0.0, r'b = 3.5000 rad is beyond its limits'),
    ],
)
def test_bad_trajectories_are_refused_and_change_nothing(names, points, stamp, match):
    f = JointTrajectoryFollower(NAMES, [0.0, 0.0], position_limits=([-3, -3], [3, 3]))
    f.set_trajectory(
        NAMES, [P(2.0, np.array([1.0, 1.0]))], 0.0, now=9.0, current_positions=[0.0, 0.0]
    )
    with pytest.raises(TrajectoryRejected, match=match):
        f.set_trajectory(names, points, stamp, 10.0, [0.5, 0.5])
    np.testing.assert_allclose(f.sample(10.0)[0], [0.5, 0.5])  # the old one goes on


def test_a_delay_resumes_the_trajectory_where_it_was():
    # A sim whose physics stood still for 0.4 s while its clock went on: the setpoint must go
    # on from where it was, not jump 0.4 s ahead along the trajectory.
    f = follower()
    f.set_trajectory(
        NAMES, [TrajectoryPoint(1.0, np.array([1.0, -2.0]))], 0.0, now=10.0,
        current_positions=[0.0, 0.0],
    )  # fmt: skip
    before = f.sample(10.3)[0]
    f.delay(0.4)
    np.testing.assert_allclose(f.sample(10.7)[0], before)
    assert f.end_time == pytest.approx(11.4)
    f.hold([0.2, 0.2])
    f.delay(5.0)  # nothing running: holds stay as they are
    np.testing.assert_allclose(f.sample(20.0)[0], [0.2, 0.2])
