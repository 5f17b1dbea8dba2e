"""The pip-only start-up: ros2-run style command lines, clean shutdown, launch files parse."""

import ast
import sys
import time
from pathlib import Path

import pytest

from gnfactor_bringup.process_graph import NodeProcess, ProcessGraph, _param_literal


def test_parameter_literals_match_ros_args_syntax():
    assert _param_literal(True) == 'true'
    assert _param_literal([0.1, -2]) == '[0.1,-2]'
    assert _param_literal('') == "''"
    assert _param_literal(['a', 'b']) == '[a,b]'


def test_command_line_is_ros2_run_style(monkeypatch, tmp_path):
    exe = tmp_path / 'lib' / 'pkg' / 'exe'
    exe.parent.mkdir(parents=True)
    exe.write_text('')
    monkeypatch.setattr('gnfactor_bringup.process_graph.executable_path', lambda p, e: exe)
    node = NodeProcess('pkg', 'exe', ['a.yaml'], {'rate': 5.0, 'on': False}, name='n1')
    assert node.command() == [
        str(exe),
        '--ros-args',
        '--params-file',
        'a.yaml',
        '-p',
        'rate:=5.0',
        '-p',
        'on:=false',
        '-r',
        '__node:=n1',
    ]


def test_graph_stops_every_process_even_if_sigint_is_ignored(monkeypatch, tmp_path):
    stubborn = tmp_path / 'stubborn.py'
    stubborn.write_text(
        'import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\ntime.sleep(60)\n'
    )
    monkeypatch.setattr(NodeProcess, 'command', lambda self: [sys.executable, str(stubborn)])
    graph = ProcessGraph(
        [NodeProcess('x', 'a', name='a'), NodeProcess('x', 'b', name='b')], log_dir=tmp_path
    )
    graph.start()
    time.sleep(0.3)
    assert graph.failed() == {}
    t0 = time.monotonic()
    codes = graph.stop(timeout=0.5)
    assert set(codes) == {'a', 'b'} and all(c != 0 for c in codes.values())
    assert time.monotonic() - t0 < 3.0


def test_missing_executable_is_a_clear_error():
    from gnfactor_bringup.process_graph import executable_path

    with pytest.raises(Exception, match='not_a_package|not found|no executable'):
        executable_path('gnfactor_bringup', 'no_such_exe')


@pytest.mark.parametrize(
    'launch_file', sorted((Path(__file__).resolve().parents[1] / 'launch').glob('*.launch.py'))
)
def test_launch_files_are_valid_python(launch_file):
    tree = ast.parse(launch_file.read_text())
    assert any(
        isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
        for n in tree.body
    )


def test_a_child_dies_with_its_killed_parent(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    pid_file = tmp_path / 'child.pid'
    parent = subprocess.Popen(
        [
            sys.executable,
            '-c',
            (
                'import subprocess, sys\n'
                'from gnfactor_bringup.process_graph import die_with_parent\n'
                'c = subprocess.Popen(["sleep", "60"], start_new_session=True, '
                'preexec_fn=die_with_parent)\n'
                f'open({str(pid_file)!r}, "w").write(str(c.pid))\n'
                'c.wait()\n'
            ),
        ]
    )
    deadline = time.monotonic() + 20
    while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(pid_file.read_text())
    os.kill(parent.pid, signal.SIGKILL)  # as subprocess.run's timeout does
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return
        with open(f'/proc/{child}/stat') as f:  # reaped by init? a zombie counts as gone
            if f.read().split()[2] == 'Z':
                return
        time.sleep(0.05)
    os.kill(child, signal.SIGKILL)
    raise AssertionError('the child outlived its killed parent')
