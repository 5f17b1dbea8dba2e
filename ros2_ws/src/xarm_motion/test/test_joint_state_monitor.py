"""The trusted arm state: non-finite, malformed, implausible and conflicting /joint_states."""

import numpy as np
import pytest

from xarm_motion.joint_state_monitor import JointStateMonitor, JointStateUnavailable

JOINTS = ['joint1', 'joint2']


def monitor(**kwargs):
    return JointStateMonitor(JOINTS, [2.0, 2.0], max_age=0.5, **kwargs)


def feed(m, t, q, names=JOINTS, stamp=None, v=()):
    return m.update(names, q, v, t, t if stamp is None else stamp)


def test_fresh_consistent_state_is_given_and_ages_out():
    m = monitor()
    with pytest.raises(JointStateUnavailable, match='no /joint_states yet'):
        m.state(0.0)
    assert feed(m, 0.0, [0.1, 0.2], v=[0.0, 0.5]) is None
    q, v = m.state(0.1)
    np.testing.assert_allclose(q, [0.1, 0.2])
    np.testing.assert_allclose(v, [0.0, 0.5])
    with pytest.raises(JointStateUnavailable, match='s old'):
        m.state(0.7)


def test_a_joint_never_received_blocks_the_state():
    m = monitor()
    feed(m, 0.0, [0.1], names=['joint1'])
    with pytest.raises(JointStateUnavailable, match="lacks \\['joint2'\\]"):
        m.state(0.0)


@pytest.mark.parametrize(
    'names, q, v, match',
    [
        (JOINTS, [np.nan, 0.0], (), 'non-finite position of joint1'),
        (JOINTS, [0.0, np.inf], (), 'non-finite position of joint2'),
        (JOINTS, [0.0, 0.0], [0.0, np.nan], 'non-finite velocity of joint2'),
        (JOINTS, [0.0], (), '2 names but 1 positions'),
        (JOINTS, [0.0, 0.0], [0.0], '2 names but 1 velocities'),
        (['joint1', 'joint1'], [0.0, 0.0], (), 'named twice'),
    ],
)
def test_bad_samples_are_refused_and_change_nothing(names, q, v, match):
    m = monitor()
    feed(m, 0.0, [0.1, 0.2])
    assert match in m.update(names, q, v, 0.01, 0.01)
    np.testing.assert_allclose(m.state(0.02)[0], [0.1, 0.2])


def test_a_second_publisher_that_disagrees_blocks_motion_until_it_stops():
    m = monitor()
    t = 0.0
    for _ in range(10):  # the real arm at rest, and a rogue publisher saying joint1 = 1.5
        assert feed(m, t, [0.0, 0.0]) is None
        reason = feed(m, t + 0.005, [1.5, 0.0])
        assert 'joint1 moved 1.500 rad' in reason
        t += 0.01
    with pytest.raises(JointStateUnavailable, match='inconsistent'):
        m.state(t)
    np.testing.assert_allclose(m.latest(), [0.0, 0.0])  # the rogue value was never taken
    assert m.counts.implausible == 10
    for _ in range(60):  # the rogue publisher stopped: 0.6 s of the real arm alone
        feed(m, t, [0.0, 0.0])
        t += 0.01
    np.testing.assert_allclose(m.state(t)[0], [0.0, 0.0])


def test_motion_within_the_velocity_limit_is_accepted_also_in_a_late_burst():
    m = monitor()
    feed(m, 0.0, [0.0, 0.0], stamp=0.0)
    # 10 samples of an arm at 2 rad/s, sent 10 ms apart, delivered together at 0.2 s.
    for k in range(1, 11):
        assert feed(m, 0.2, [0.02 * k, 0.0], stamp=0.01 * k) is None
    np.testing.assert_allclose(m.latest(), [0.2, 0.0])


def test_a_forged_stamp_cannot_widen_the_bound_much():
    m = monitor()
    feed(m, 0.0, [0.0, 0.0], stamp=0.0)
    assert 'moved' in feed(m, 0.01, [1.0, 0.0], stamp=100.0)  # bound 0.65 rad, not 300


def test_a_starved_subscriber_gets_a_burst_with_gaps():
    m = monitor()
    feed(m, 0.0, [0.0, 0.0], stamp=0.0)
    # the newest of a dropped queue: 150 ms of motion at 2 rad/s, delivered 10 ms later
    assert feed(m, 0.01, [0.3, 0.0], stamp=0.15) is None


def test_a_real_jump_that_persists_is_reanchored():
    m = monitor()
    feed(m, 0.0, [0.0, 0.0])
    t = 0.01
    for _ in range(3):  # the arm was teleported (a simulator reset): refused at first
        assert 'moved' in feed(m, t, [1.0, 0.0])
        t += 0.01
    with pytest.raises(JointStateUnavailable, match='inconsistent'):
        m.state(t)
    while m.counts.reanchored == 0 and t < 0.2:  # and it stays there: taken after 5 samples
        feed(m, t, [1.0, 0.0])
        t += 0.01
    assert m.counts.reanchored == 1 and t < 0.1
    np.testing.assert_allclose(m.latest(), [1.0, 0.0])
    with pytest.raises(JointStateUnavailable, match='inconsistent'):
        m.state(t)  # the refusals still count for max_age
    while t < 0.65:
        assert feed(m, t, [1.0, 0.0]) is None
        t += 0.01
    np.testing.assert_allclose(m.state(t)[0], [1.0, 0.0])


def test_a_paused_second_publisher_never_yields_a_usable_state():
    m = monitor()
    feed(m, 0.0, [0.0, 0.0])
    t = 0.01
    for _ in range(6):  # the true publisher starves; a rogue one says joint1 = 1.5
        feed(m, t, [1.5, 0.0])
        t += 0.01
    assert m.counts.reanchored == 1  # taken for a real jump...
    for _ in range(100):  # ...but the true one comes back: refused, and nothing is usable
        assert 'moved' in feed(m, t, [0.0, 0.0])
        feed(m, t + 0.005, [1.5, 0.0])
        t += 0.01
        with pytest.raises(JointStateUnavailable, match='inconsistent'):
            m.state(t)


def test_other_joints_are_kept_separately():
    m = monitor()
    feed(m, 0.0, [0.1, 0.2, 0.4], names=['joint1', 'joint2', 'drive_joint'])
    assert m.other == {'drive_joint': pytest.approx(0.4)}


def test_other_joints_age_out_like_the_arm():
    m = monitor()
    feed(m, 0.0, [0.1, 0.2, 0.4], names=['joint1', 'joint2', 'drive_joint'])
    assert m.other_position('drive_joint', 0.3) == pytest.approx(0.4)
    assert m.other_position('drive_joint', 0.6) is None
    assert m.other_position('left_finger_joint', 0.0) is None


def test_a_jump_on_a_clock_that_stands_still_is_reanchored():
    # Under sim time the node clock moves in /clock steps: the jump and the samples after it
    # can share the last accepted sample's receive time.
    m = monitor()
    feed(m, 30.7, [0.0, 0.0], stamp=30.70)
    for k in range(1, 12):
        feed(m, 30.7 if k < 4 else 30.8, [2.0, 0.0], stamp=30.70 + 0.01 * k)
    assert m.counts.reanchored == 1
    np.testing.assert_allclose(m.latest(), [2.0, 0.0])


def test_the_real_xarms_merged_joint_states_with_nan_gripper_velocities_are_taken():
    """The real robot's /joint_states are taken: only the joints planned for must be finite.

    They are joint_state_publisher's merge of xarm_api's xarm/joint_states: arm joints with
    velocities and the six gripper joints with NaN velocity (xarm_driver.cpp publishes them so).
    """
    gripper = [
        'drive_joint',
        'left_finger_joint',
        'left_inner_knuckle_joint',
        'right_outer_knuckle_joint',
        'right_finger_joint',
        'right_inner_knuckle_joint',
    ]
    m = monitor()
    names = JOINTS + gripper
    assert feed(m, 0.0, [0.1, 0.2] + [0.4] * 6, names=names, v=[0.0, 0.1] + [np.nan] * 6) is None
    np.testing.assert_allclose(m.state(0.05)[1], [0.0, 0.1])
    assert m.other['drive_joint'] == 0.4
    # A NaN gripper position is skipped: the last finite reading stays.
    assert feed(m, 0.1, [0.1, 0.2] + [np.nan] * 6, names=names, v=[0.0] * 8) is None
    assert m.other['drive_joint'] == 0.4 and m.other_time['drive_joint'] == 0.0
    # An arm joint's NaN velocity is still refused.
    assert 'non-finite velocity of joint2' in feed(
        m, 0.2, [0.1, 0.2] + [0.4] * 6, names=names, v=[0.0, np.nan] + [np.nan] * 6
    )


def test_predicted_moves_the_last_sample_on_by_its_velocity_from_its_stamp():
    # The estop's hold point: a sample stamped 0.00, received 0.02, read at 0.03 is 30 ms old.
    m = monitor()
    feed(m, 0.02, [0.1, 0.2], stamp=0.0, v=[1.0, -2.0])
    np.testing.assert_allclose(m.predicted(0.03), [0.13, 0.14])
    # No further than the horizon: a stale velocity must not fling the hold point away.
    np.testing.assert_allclose(m.predicted(0.4, horizon=0.1), [0.2, 0.0])
    with pytest.raises(JointStateUnavailable, match='s old'):
        m.predicted(0.9)
    # A sample stamped ahead of the reader's clock (skew) is not extrapolated backwards.
    ahead = monitor()
    feed(ahead, 0.02, [0.1, 0.2], stamp=0.05, v=[1.0, -2.0])
    np.testing.assert_allclose(ahead.predicted(0.03), [0.1, 0.2])


def test_predicted_without_a_stamp_ages_from_the_arrival():
    m = JointStateMonitor(JOINTS, [2.0, 2.0], max_age=0.5)
    m.update(JOINTS, [0.0, 0.0], [0.5, 0.5], 1.0, None)
    np.testing.assert_allclose(m.predicted(1.04), [0.02, 0.02])
