"""Keyframe validation, pairing by stamp and the approach rule."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xarm_motion.keyframe_execution import (
    KeyframePlanner,
    KeyframeRejected,
    StampPairer,
    StatusMemory,
    Workspace,
    gripper_outcome,
    make_keyframe,
)
from xarm_motion.kinematics import ArmKinematics
from xarm_motion.trajectory_planning import JointLimits, JointMotionPlanner

HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])
WS = Workspace(np.array([0.05, -0.6, -0.02]), np.array([0.9, 0.6, 0.8]))
DOWN = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])).as_quat()
NAMES = ['gripper_open', 'ignore_collisions']


def test_valid_keyframe_is_normalised():
    kf = make_keyframe('link_base', (0.4, 0, 0.2), DOWN * 1.05, NAMES, [1.0, 0.0], WS)
    assert np.isclose(np.linalg.norm(kf.quaternion), 1.0)
    assert kf.gripper_open and not kf.ignore_collisions


@pytest.mark.parametrize(
    'args, match',
    [
        (('world', (0.4, 0, 0.2), DOWN, [1.0, 1.0]), "frame_id is 'world'"),
        (('link_base', (0.4, np.inf, 0.2), DOWN, [1.0, 1.0]), 'non-finite'),
        (('link_base', (0.4, 0, 0.2), (0, 0, 0, 0), [1.0, 1.0]), 'zero quaternion'),
        (('link_base', (0.4, 0, 0.2), (0, 0, 0, 3.0), [1.0, 1.0]), 'norm 3.000'),
        (('link_base', (0.4, 0, 0.95), DOWN, [1.0, 1.0]), 'outside the workspace'),
        (('link_base', (0.4, 0, 0.2), DOWN, [0.5, 1.0]), 'gripper_open = 0.0 or 1.0'),
    ],
)
def test_bad_keyframes_are_rejected_with_the_reason(args, match):
    frame, position, quaternion, values = args
    with pytest.raises(KeyframeRejected, match=match):
        make_keyframe(frame, position, quaternion, NAMES, values, WS)


def test_approach_goes_through_a_pre_pose_backed_off_along_tool_z():
    kin = ArmKinematics()
    planner = KeyframePlanner(
        kin, JointMotionPlanner(JointLimits.uniform(6)), approach_distance=0.1, approach_steps=3
    )
    tilted = (Rotation.from_euler('y', 30, degrees=True) * Rotation.from_quat(DOWN)).as_quat()
    kf = make_keyframe('link_base', (0.45, 0.1, 0.15), tilted, NAMES, [0.0, 0.0], WS)
    plan = planner.plan(kf, HOME)
    assert len(plan.waypoints) == 5 and plan.gripper_position == 0.85
    pre, goal = kin.fk(plan.waypoints[1]), kin.fk(plan.waypoints[-1])
    np.testing.assert_allclose(goal[:3, 3], kf.position, atol=1e-3)
    np.testing.assert_allclose(pre[:3, 3], kf.position - 0.1 * goal[:3, 2], atol=1e-3)
    # The straight-in part stays within 2 mm of the line (joint-space interpolation between
    # IK answers 3.3 cm apart; a single 10 cm step strays ~5 mm).
    seg = plan.trajectory.positions[
        plan.trajectory.times
        >= plan.trajectory.times[
            np.argmin(np.linalg.norm(plan.trajectory.positions - plan.waypoints[1], axis=1))
        ]
    ]
    line = goal[:3, 2]
    for q in seg:
        p = kin.fk(q)[:3, 3] - kf.position
        assert np.linalg.norm(p - np.dot(p, line) * line) < 0.002
    ignore = make_keyframe('link_base', (0.45, 0.1, 0.15), tilted, NAMES, [1.0, 1.0], WS)
    assert len(planner.plan(ignore, HOME).waypoints) == 2


def test_unreachable_keyframe_raises():
    planner = KeyframePlanner(ArmKinematics(), JointMotionPlanner(JointLimits.uniform(6)))
    kf = make_keyframe('link_base', (0.88, 0.55, 0.75), DOWN, NAMES, [1.0, 1.0], WS)
    with pytest.raises(KeyframeRejected, match='unreachable'):
        planner.plan(kf, HOME)


def test_pairer_pairs_by_stamp_in_either_order_and_expires_lone_halves():
    pairer = StampPairer(timeout=0.5)
    assert pairer.add_pose((1, 0), 'pose1', now=0.0) is None
    assert pairer.add_gripper((2, 0), 'grip2', now=0.1) is None
    assert pairer.add_gripper((1, 0), 'grip1', now=0.2) == ('pose1', 'grip1')
    assert pairer.add_pose((2, 0), 'pose2', now=0.3) == ('pose2', 'grip2')
    assert pairer.add_pose((3, 0), 'pose3', now=0.4) is None
    assert pairer.expire(now=0.8) == []
    assert pairer.expire(now=1.0) == [('pose', (3, 0))]
    assert pairer.add_gripper((3, 0), 'late', now=1.1) is None


def test_status_memory_keeps_the_latest_status_of_recent_stamps():
    memory = StatusMemory(capacity=2)
    assert memory.get((1, 0)) is None
    memory.record((1, 0), b'a', 2)
    memory.record((1, 0), b'a', 4)
    assert memory.get((1, 0)) == (b'a', 4)
    memory.record((2, 0), b'b', 6)
    memory.record((1, 0), b'a', 4)  # touched again: (2, 0) is now the oldest
    memory.record((3, 0), b'c', 2)
    assert (
        memory.get((2, 0)) is None
        and memory.get((1, 0)) == (b'a', 4)
        and memory.get((3, 0)) == (b'c', 2)
    )


def test_the_tcp_path_is_checked_against_the_table_and_the_box():
    from xarm_motion.keyframe_execution import KeyframeRejected, Workspace, check_tcp_path

    ws = Workspace(np.array([0.0, -0.5, -0.02]), np.array([0.9, 0.5, 0.8]))
    path = np.array([[0.3, 0.0, 0.3], [0.35, 0.0, 0.05], [0.4, 0.0, 0.2]])
    check_tcp_path(path, ws, 0.0)
    with pytest.raises(KeyframeRejected, match='below the table plane 0.100 m'):
        check_tcp_path(path, ws, 0.1)
    with pytest.raises(KeyframeRejected, match='outside the workspace'):
        check_tcp_path(np.vstack([path, [[0.95, 0.0, 0.3]]]), ws, 0.0)


def test_the_planned_tcp_path_follows_fk():
    from xarm_motion.keyframe_execution import tcp_path
    from xarm_motion.trajectory_planning import JointLimits, JointMotionPlanner

    kin = ArmKinematics()
    q0 = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])
    traj = JointMotionPlanner(JointLimits.uniform(6)).plan([q0, q0 + 0.2])
    path = tcp_path(kin, traj, stride=5)
    np.testing.assert_allclose(path[0], kin.fk(q0)[:3, 3])
    np.testing.assert_allclose(path[-1], kin.fk(q0 + 0.2)[:3, 3])


@pytest.mark.parametrize(
    'target, final, start, ok, words',
    [
        (0.85, 0.851, 0.0, True, 'reached'),
        (0.85, 0.31, 0.0, True, 'holding an object'),  # a grasp: stopped on the object
        (0.85, 0.29, 0.31, True, 'holding an object'),  # re-closing on it: a little spring-back
        (0.85, 0.31, None, True, 'holding an object'),  # no reading: judged on the result alone
        # Closed, then reset to open under the goal (a sim episode build): not a grasp.
        (0.85, 0.0, 0.85, False, 'moved away from its target'),
        (0.0, 0.4, 0.85, False, 'stuck at 0.400 rad opening'),
        (0.0, 0.85, 0.0, False, 'moved away from its target'),
    ],
)
def test_gripper_outcome_tells_a_grasp_from_a_gripper_moved_by_something_else(
    target, final, start, ok, words
):
    succeeded, what = gripper_outcome(target, final, start)
    assert succeeded is ok
    assert words in what
