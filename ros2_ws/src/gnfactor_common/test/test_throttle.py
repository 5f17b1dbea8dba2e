"""Log throttling per (topic, problem), and the throttled logger."""

from gnfactor_common.throttle import LogThrottle, ThrottledLogger, problem_key


def test_throttle_per_key_counts_what_it_held_back():
    t = LogThrottle(5.0)
    assert t.check(('/a', 'encoding'), 0.0) == 0
    assert t.check(('/a', 'encoding'), 1.0) is None
    assert t.check(('/a', 'encoding'), 2.0) is None
    assert t.check(('/a', 'step'), 2.0) == 0  # another problem: at once
    assert t.check(('/b', 'encoding'), 2.5) == 0  # another topic: at once
    assert t.check(('/a', 'encoding'), 5.0) == 2  # period over: two were held back
    assert t.check(('/a', 'encoding'), 6.0) is None


def test_throttle_remembers_a_bounded_number_of_keys():
    t = LogThrottle(5.0, max_keys=4)
    for i in range(1000):
        assert t.check(('/a', f'problem {i}'), 0.0) == 0
    assert len(t._last) == 4 and len(t._held) <= 4
    assert t.check(('/a', 'problem 999'), 1.0) is None  # the newest keys are still throttled


def test_problem_keys_leave_the_values_out():
    assert problem_key('drive_joint position is nan') != problem_key(
        'drive_joint position 5 rad is outside [0, 1]'
    )
    assert problem_key('joint2 position is 1e999') == problem_key('joint3 position is -2.5')
    assert (
        problem_key("frame_id 'a' is not 'b'")
        == problem_key("frame_id 'xyz' is not 'b'")
        == 'frame_id # is not #'
    )
    assert len(problem_key('x' * 1000)) == 60


class _Logger:
    def __init__(self):
        self.lines = []

    def warn(self, text):
        self.lines.append(('warn', text))

    def error(self, text):
        self.lines.append(('error', text))


def test_the_throttled_logger_logs_at_the_level_asked_and_counts_the_held_back():
    now = [0.0]
    logger = _Logger()
    log = ThrottledLogger(logger, 5.0, clock=lambda: now[0])
    assert log.log('a', 'bad frame', level='error')
    for _ in range(3):
        now[0] += 1.0
        assert not log.log('a', 'bad frame', level='error')
    assert log.log('b', 'other problem')  # another key: at once, default level warn
    now[0] = 6.0
    assert log.log('a', 'bad frame', level='error')
    assert logger.lines == [
        ('error', 'bad frame'),
        ('warn', 'other problem'),
        ('error', 'bad frame (3 more since the last report)'),
    ]
