"""Log throttling per (topic, problem) and the diagnostics counters."""
from gnfactor_perception.reporting import OK, WARN, LogThrottle, VoxelizerStats, problem_key


def test_throttle_per_key_counts_what_it_held_back():
    t = LogThrottle(5.0)
    assert t.check(('/a', 'encoding'), 0.0) == 0
    assert t.check(('/a', 'encoding'), 1.0) is None
    assert t.check(('/a', 'encoding'), 2.0) is None
    assert t.check(('/a', 'step'), 2.0) == 0              # another problem: at once
    assert t.check(('/b', 'encoding'), 2.5) == 0          # another topic: at once
    assert t.check(('/a', 'encoding'), 5.0) == 2          # period over: two were held back
    assert t.check(('/a', 'encoding'), 6.0) is None


def test_stats_report_levels_and_values():
    s = VoxelizerStats()
    level, message, _ = s.report({})
    assert (level, message) == (OK, 'waiting for camera frames')
    s.received('/cam/color')
    level, message, _ = s.report({})
    assert level == WARN and 'no cloud' in message
    s.received('/cam/color')
    s.published(0.004, 120)
    s.drop('unpaired_depth', 2)
    level, message, values = s.report({'grid_size': '100'})
    values = dict(values)
    assert level == OK and message.startswith('1 clouds, 4.0 ms')
    assert values['frames_in /cam/color'] == '2' and values['frames_out'] == '1'
    assert values['dropped unpaired_depth'] == '2' and values['dropped total'] == '2'
    assert values['processing_ms last period mean'] == '4.000'
    assert values['occupied_cells last'] == '120' and values['grid_size'] == '100'
    s.drop('bad_color', error='/cam/color: unsupported colour encoding')
    level, message, values = s.report({})
    assert level == WARN and 'unsupported colour encoding' in message
    assert dict(values)['processing_ms last period mean'] == 'n/a'
    assert dict(values)['processing_ms max'] == '4.000'
    assert s.report({})[0] == OK                            # a new period, nothing bad in it


def test_throttle_remembers_a_bounded_number_of_keys():
    t = LogThrottle(5.0, max_keys=4)
    for i in range(1000):
        assert t.check(('/a', f'problem {i}'), 0.0) == 0
    assert len(t._last) == 4 and len(t._held) <= 4
    assert t.check(('/a', 'problem 999'), 1.0) is None  # the newest keys are still throttled


def test_problem_keys_leave_the_values_out():
    assert problem_key('drive_joint position is nan') != problem_key('drive_joint position 5 rad is outside [0, 1]')
    assert problem_key('joint2 position is 1e999') == problem_key('joint3 position is -2.5')
    assert problem_key("frame_id 'a' is not 'b'") == problem_key("frame_id 'xyz' is not 'b'") == 'frame_id # is not #'
    assert len(problem_key('x' * 1000)) == 60
