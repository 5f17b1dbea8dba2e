"""Ruckig planning: limits are never exceeded, motions end at rest exactly at the goal."""

import numpy as np
import pytest

from xarm_motion.trajectory_planning import JointLimits, JointMotionPlanner


def test_sampled_trajectories_respect_limits_and_end_at_rest():
    limits = JointLimits.uniform(6, velocity=2.14, acceleration=10.0, jerk=50.0)
    planner = JointMotionPlanner(limits)
    rng = np.random.default_rng(3)
    for _ in range(50):
        waypoints = [rng.uniform(-2, 2, 6) for _ in range(rng.integers(2, 4))]
        traj = planner.plan(waypoints, dt=0.01)
        assert np.all(np.diff(traj.times) > 0)
        assert np.all(np.abs(traj.velocities) <= limits.max_velocity + 1e-6)
        assert np.all(np.abs(traj.accelerations) <= limits.max_acceleration + 1e-6)
        # Jerk between samples (finite difference) stays within the limit (plus sampling slack).
        jerk = np.diff(traj.accelerations, axis=0) / np.diff(traj.times)[:, None]
        assert np.all(np.abs(jerk) <= limits.max_jerk * 1.01 + 1e-6)
        np.testing.assert_allclose(traj.positions[0], waypoints[0])
        np.testing.assert_allclose(traj.positions[-1], waypoints[-1], atol=1e-12)
        assert np.all(traj.velocities[-1] == 0) and np.all(traj.accelerations[-1] == 0)
        # Positions are consistent with the velocities (no teleporting between samples).
        step = np.abs(np.diff(traj.positions, axis=0))
        assert np.all(step <= limits.max_velocity * np.diff(traj.times)[:, None] + 1e-6)


def test_motion_is_time_optimal_for_a_velocity_limited_move():
    limits = JointLimits.uniform(1, velocity=1.0, acceleration=100.0, jerk=10000.0)
    traj = JointMotionPlanner(limits).plan([[0.0], [2.0]])
    # Nearly all of it at full speed: duration just above distance / velocity.
    assert 2.0 < traj.duration < 2.05


def test_zero_length_motion_and_bad_limits():
    planner = JointMotionPlanner(JointLimits.uniform(2))
    traj = planner.plan([[0.5, 0.5], [0.5, 0.5]])
    assert traj.duration == 0.0 and len(traj.times) == 1
    with pytest.raises(ValueError, match='max_velocity'):
        JointLimits(np.array([1.0, -1.0]), np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match='at least'):
        planner.plan([[0.0, 0.0]])
