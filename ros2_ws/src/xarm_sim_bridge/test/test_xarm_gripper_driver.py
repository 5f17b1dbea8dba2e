"""The sim's model of xarm_api's gripper action (xarm_driver.cpp) and its judgement."""

import pytest

from xarm_motion.keyframe_execution import gripper_outcome
from xarm_sim_bridge.xarm_gripper_driver import (
    GripperDriverConfig,
    XArmGripperDriverModel,
    to_position,
    to_pulses,
)


def test_units_are_the_drivers():
    assert to_pulses(0.0) == 850 and to_pulses(0.85) == 0  # 850 pulses = open
    assert to_position(850) == 0.0 and to_position(0) == pytest.approx(0.85)
    assert to_pulses(1.0) == 150  # the driver's fabs(): 1.0 rad would open it to 150 pulses


def run(model, goal, positions, start=0.0):
    """Poll at 100 Hz with the gripper at positions[k] (rad) at tick k; return ticks used."""
    for k, q in enumerate(positions):
        model.poll(start + 0.01 * (k + 1), q)
        if goal.done:
            return k + 1
    return None


def test_a_free_move_succeeds_after_the_position_settles_at_the_target():
    model = XArmGripperDriverModel()
    goal, drive = model.start(0.85, 0.0)
    assert drive == pytest.approx(0.85)
    # 0.5 s of closing, then at the target: 10 still polls at 10 Hz = 1 s more.
    path = [min(0.85, 0.85 * k / 50) for k in range(1, 300)]
    ticks = run(model, goal, path)
    assert 140 <= ticks <= 170
    assert goal.result == pytest.approx(0.85)
    assert len(model.take_feedback(goal)) >= 14  # every 10 Hz reading is feedback
    assert gripper_outcome(0.85, goal.result) == (True, 'gripper reached 0.850 rad')


def test_closing_on_an_object_ends_where_the_fingers_stopped():
    model = XArmGripperDriverModel()
    goal, _ = model.start(0.85, 0.0)
    path = [min(0.5, 0.85 * k / 50) for k in range(1, 400)]  # blocked at 0.5 rad
    ticks = run(model, goal, path)
    assert ticks is not None and goal.result == pytest.approx(0.5)
    ok, what = gripper_outcome(0.85, goal.result)
    assert ok and 'holding an object' in what


def test_an_opening_move_that_does_not_open_is_a_failure():
    ok, what = gripper_outcome(0.0, 0.4)
    assert not ok and 'stuck' in what


def test_a_gripper_that_never_settles_ends_on_the_sdk_timeout():
    model = XArmGripperDriverModel(GripperDriverConfig())
    goal, _ = model.start(0.85, 0.0)
    wobble = [0.3 + 0.1 * (k % 20 < 10) for k in range(1200)]
    ticks = run(model, goal, wobble)
    assert ticks == pytest.approx(1000, abs=15)  # 10 s


def test_a_newer_goal_moves_the_gripper_and_the_older_ends_where_it_is():
    model = XArmGripperDriverModel()
    first, _ = model.start(0.85, 0.0)
    second, drive = model.start(0.0, 0.05)
    assert drive == 0.0
    ticks = run(model, second, [0.0] * 300, start=0.05)
    assert ticks is not None and first.done and first.result == pytest.approx(0.0)


def test_a_delay_does_not_count_a_pause_as_a_stopped_gripper():
    # The gripper closing, then the sim's physics stands still for 2 s while its clock goes on.
    # Polled at the new time without the delay, the 20 missed polls would all read the same
    # position and end the goal "stopped" at 0.34 rad; with it, the goal waits for the gripper.
    for delayed in (False, True):
        model = XArmGripperDriverModel()
        goal, _ = model.start(0.85, 0.0)
        assert run(model, goal, [0.85 * k / 50 for k in range(1, 21)]) is None  # 0.2 s closing
        if delayed:
            model.delay(2.0)
        model.poll(2.2, 0.34)
        assert goal.done is not delayed
        if delayed:  # goes on closing, and ends at the target
            ticks = run(model, goal, [min(0.85, 0.34 + 0.017 * k) for k in range(400)], 2.2)
            assert ticks is not None and goal.result == pytest.approx(0.85)
