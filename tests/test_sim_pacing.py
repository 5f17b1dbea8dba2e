"""System test: the sim's max_speed paces a faster-than-real-time sim (/clock over wall time).

collect and evaluate run the sim with realtime false. Flat out it takes a whole core that act and
the voxelizer need on a 2-core machine; `max_speed` (`--sim-speed`) caps sim seconds per wall
second. A bad value stops the node at start with a message that names it.
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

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
    # A starved sim falls more than 0.1 s behind, gives up catching up (its stamps jump ahead,
    # docs/interfaces.md), and must say so in its log, since an episode's outcome can depend on
    # it. SIGSTOP for 0.5 s starves it on any machine: a tick rate too high for the loop did not
    # (a 2-core EPYC VM of 2026-12-22 ran 2000 ticks per wall second and never fell behind).
    g = graph(_sim(tmp_path, realtime=True))
    stamps: list[float] = []
    probe.create_subscription(
        JointState,
        '/joint_states',
        lambda msg: stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9),
        100,
    )
    wait_for(lambda: len(stamps) > 20, 30.0, "the sim's /joint_states")
    assert 'behind its pace' not in read_log(tmp_path, 'sim')
    sim = g.processes['sim']
    sim.send_signal(signal.SIGSTOP)
    time.sleep(0.5)
    sim.send_signal(signal.SIGCONT)
    wait_for(
        lambda: (
            'behind its pace: not caught up, the clock jumps ahead' in read_log(tmp_path, 'sim')
        ),
        30.0,
        "the sim's warning that it fell behind",
    )
    after = len(stamps)
    wait_for(lambda: len(stamps) > after + 50, 10.0, '/joint_states going on after the warning')
    assert not g.failed(), read_log(tmp_path, 'sim')


def test_a_real_time_sim_that_stood_still_goes_on_along_its_trajectory(graph, probe, tmp_path):
    # A starved sim's physics stands still while the wall clock goes on (SIGSTOP for 0.6 s
    # mid-trajectory stands in for a loaded machine). The controllers must wait with physics:
    # the arm goes on from where it was at the planned speed, and the trajectory takes its 2 s
    # of physics, instead of its setpoint jumping 0.6 s ahead (a jerk that knocked the stick and
    # the brush of drag_stick and sweep_to_dustpan off course under load).
    g = graph(_sim(tmp_path, realtime=True))
    names = [f'joint{i}' for i in range(1, 7)]
    lock = threading.Lock()
    states: list[tuple[float, np.ndarray]] = []  # (stamp s, joint1..6 rad)

    def on_joints(msg: JointState) -> None:
        q = np.array([msg.position[msg.name.index(n)] for n in names])
        with lock:
            states.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, q))

    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    probe.create_subscription(JointState, '/joint_states', on_joints, reliable)
    pub = probe.create_publisher(JointTrajectory, '/xarm6_traj_controller/joint_trajectory', 10)
    wait_for(lambda: len(states) > 20 and pub.get_subscription_count() > 0, 30.0, 'the sim')
    with lock:
        start, home = len(states), states[-1][1]
    target = home + np.array([0.6, 0, 0, 0, 0, 0])
    point = JointTrajectoryPoint(positions=target.tolist(), velocities=[0.0] * 6)
    point.time_from_start.sec = 2  # cubic: peak 1.5 x 0.3 = 0.45 rad/s
    pub.publish(JointTrajectory(joint_names=names, points=[point]))

    def joint1() -> float:
        with lock:
            return float(states[-1][1][0])

    wait_for(lambda: abs(joint1() - home[0]) > 0.01, 10.0, 'the arm moving')
    time.sleep(0.5)
    sim = g.processes['sim']
    sim.send_signal(signal.SIGSTOP)
    time.sleep(0.6)
    sim.send_signal(signal.SIGCONT)
    wait_for(lambda: abs(joint1() - target[0]) < 0.002, 15.0, 'the arm at the target')
    time.sleep(0.5)
    with lock:
        t = np.array([s for s, _ in states[start:]])
        q = np.array([q[0] for _, q in states[start:]])
    dt, dq = np.diff(t), np.diff(q)
    ticks = dt < 0.05  # consecutive control ticks (0.01 s), not the stamps' jump
    assert (~ticks).any() and dt[~ticks].max() > 0.4, 'the sim did not stand still'
    speed = np.abs(dq[ticks] / dt[ticks])
    assert speed.max() < 0.6, f'{speed.max():.2f} rad/s: the setpoint jumped ahead'
    first = np.flatnonzero(np.abs(q - home[0]) > 0.005)[0]
    arrived = np.flatnonzero(np.abs(q - target[0]) < 0.01)[0]
    physics = dt[first:arrived][ticks[first:arrived]].sum()
    assert 1.6 < physics < 2.4, f'the trajectory took {physics:.2f} s of physics, not 2'
    assert 'the controllers wait' in read_log(tmp_path, 'sim')
    assert not g.failed(), read_log(tmp_path, 'sim')
