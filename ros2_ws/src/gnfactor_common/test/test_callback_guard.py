"""CallbackGuard: an exception in a callback is logged with its place, counted, never raised."""

from types import SimpleNamespace

from gnfactor_common.callback_guard import CallbackGuard


def test_an_exception_is_logged_with_its_place_and_swallowed():
    lines = []
    now = [0.0]
    guard = CallbackGuard(lines.append, period=5.0, clock=lambda: now[0])

    def bad(msg):
        raise KeyError(msg)

    cb = guard.wrap('/joint_states', bad)
    assert cb('x') is None
    assert len(lines) == 1 and lines[0].startswith("/joint_states: unexpected error KeyError: 'x'")
    assert 'keeps running' in lines[0] and 'Traceback' in lines[0]
    cb('y')
    cb('z')
    assert len(lines) == 1  # throttled per place and type
    now[0] = 6.0
    cb('w')
    assert len(lines) == 2 and '(2 more since the last report)' in lines[1]
    assert guard.counts['/joint_states'] == 4 and guard.total == 4


def test_a_good_callback_passes_its_result_through():
    guard = CallbackGuard(lambda text: None)
    assert guard.wrap('t', lambda a, b: a + b)(2, 3) == 5
    assert guard.total == 0


def test_a_failing_service_still_answers_failure_with_the_reason():
    lines = []
    guard = CallbackGuard(lines.append)

    def broken(request, response):
        raise FileNotFoundError('no such directory')

    response = guard.wrap_service('/recorder/start', broken)(
        None, SimpleNamespace(success=True, message='')
    )
    assert response.success is False
    assert (
        response.message
        == 'internal error in /recorder/start: FileNotFoundError: no such directory'
    )
    assert lines and lines[0].startswith('/recorder/start: unexpected error FileNotFoundError')
