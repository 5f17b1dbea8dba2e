"""System test: `ros2 run gnfactor_bringup graph` starts a described graph without `ros2 launch`.

The pip-only starter runs gnfactor_bringup.graph's 'sim_motion' (the same description the launch
file expands): its nodes come up and talk over DDS, and Ctrl-C (SIGINT) stops every one of
them with exit code 0, leaving no process behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

from sensor_msgs.msg import JointState

from gnfactor_bringup.process_graph import die_with_parent, executable_path

from support import wait_for


def children_of(pid: int) -> list[int]:
    """Return the processes whose parent is `pid` (Linux /proc)."""
    out = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as f:
                    if int(f.read().rsplit(')', 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, IndexError, ValueError):
                continue
    return out


def test_the_pip_starter_runs_sim_motion_and_stops_it_on_ctrl_c(probe, tmp_path):
    states: list[JointState] = []
    probe.create_subscription(JointState, '/joint_states', states.append, 10)
    log = tmp_path / 'starter.log'  # a file, not a pipe: node output never blocks on it
    with open(log, 'w') as out_file:
        starter = subprocess.Popen(
            [
                str(executable_path('gnfactor_bringup', 'graph')),
                'sim_motion',
                'realtime:=false',
                'camera_profile:=128x128',
                f'calibration_file:={tmp_path / "cam.yaml"}',
            ],
            stdout=out_file,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=die_with_parent,
        )
    try:
        wait_for(lambda: len(states) > 20, 60.0, "the sim's /joint_states through the starter")
        nodes = children_of(starter.pid)
        assert len(nodes) == 3, f'sim, state_publisher, trajectory expected: {nodes}'
        assert starter.poll() is None
        starter.send_signal(signal.SIGINT)
        # SIGINT, then SIGTERM and SIGKILL 5 s apart to any node still there: 15 s at most.
        starter.wait(timeout=60)
    finally:
        if starter.poll() is None:
            starter.kill()
    out = log.read_text()
    assert starter.returncode == 0, out
    assert 'graph sim_motion: 3 nodes running' in out
    time.sleep(0.5)
    alive = [pid for pid in nodes if os.path.exists(f'/proc/{pid}')]
    assert not alive, f'node processes left running: {alive}'
