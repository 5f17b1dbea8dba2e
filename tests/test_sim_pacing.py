"""System test: the sim's max_speed paces a faster-than-real-time sim (/clock over wall time).

collect and evaluate run the sim with realtime false. Flat out it takes a whole core that act and
the voxelizer need on a 2-core machine; `max_speed` (`--sim-speed`) caps sim seconds per wall
second. A bad value stops the node at start with a message that names it.
"""

from __future__ import annotations

import subprocess
import threading
import time

from rosgraph_msgs.msg import Clock

from gnfactor_bringup.process_graph import NodeProcess, share_path

from support import read_log, wait_for


def _sim(tmp_path, **parameters) -> NodeProcess:
    return NodeProcess(
        'xarm_sim_bridge',
        'sim',
        [share_path('xarm_sim_bridge', 'config', 'sim.yaml')],
        {
            'realtime': False,
            'camera_rate': 0.0,
            'calibration_file': str(tmp_path / 'cam.yaml'),
            **parameters,
        },
    )


def _speed(probe, seconds: float) -> float:
    """Sim seconds per wall second on /clock over `seconds` of wall time."""
    lock = threading.Lock()
    samples: list[tuple[float, float]] = []

    def on_clock(msg: Clock) -> None:
        with lock:
            samples.append((time.monotonic(), msg.clock.sec + msg.clock.nanosec * 1e-9))

    sub = probe.create_subscription(Clock, '/clock', on_clock, 10)
    try:
        wait_for(lambda: len(samples) > 10, 30.0, "the sim's /clock")
        with lock:
            start = samples[-1]
        time.sleep(seconds)
        with lock:
            end = samples[-1]
    finally:
        probe.destroy_subscription(sub)
    return (end[1] - start[1]) / (end[0] - start[0])


def test_max_speed_caps_sim_seconds_per_wall_second(graph, probe, tmp_path):
    graph(_sim(tmp_path, max_speed=1.5))
    speed = _speed(probe, 4.0)
    # At most the cap (a few per cent for the wall clock's read of the samples), and running.
    assert 0.3 < speed <= 1.5 * 1.05, f'{speed:.2f} sim s per wall s with max_speed 1.5'
    log = (tmp_path / 'logs' / 'sim.log').read_text()
    assert 'at most 1.5x real time (/clock)' in log


def test_a_negative_max_speed_stops_the_sim_with_a_message(tmp_path):
    node = _sim(tmp_path, max_speed=-1.0)
    done = subprocess.run(node.command(), capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert 'max_speed must be >= 0 (0 = no limit), got -1.0' in done.stdout + done.stderr


def test_a_real_time_sim_that_falls_behind_says_so_and_runs_on(graph, probe, tmp_path):
    # 2000 control ticks per wall second is more than this Python loop can do: it falls more than
    # 0.1 s behind, gives up catching up (its stamps jump ahead, docs/interfaces.md), and must say
    # so in its log, since an episode's outcome can depend on it.
    g = graph(_sim(tmp_path, realtime=True, control_period=0.0005, physics_timestep=0.0005))
    wait_for(
        lambda: (
            'behind its pace: not caught up, the clock jumps ahead' in read_log(tmp_path, 'sim')
        ),
        30.0,
        "the sim's warning that it fell behind",
    )
    time.sleep(2.0)
    assert not g.failed(), read_log(tmp_path, 'sim')
