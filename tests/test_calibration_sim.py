"""System test: `calibrate` against `sim` (board in the gripper) and `trajectory`, over DDS.

The sim writes its camera's exact extrinsics (calibration_file): the hand-eye calibration run
through real node processes must find the same camera pose (5 mm, 0.5 deg), and refuse with
a reason, writing nothing, when the board is not seen or the poses are degenerate.
"""

from __future__ import annotations

import subprocess
import time

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from gnfactor_bringup.process_graph import NodeProcess, share_path
from gnfactor_perception import hand_eye as he
from gnfactor_perception.calibration import load_camera_extrinsics

from support import read_log, wait_for

# 640x480 (the sim's profile), rendered twice a second: enough for one image per pose. The
# physics thread renders (~0.25 s a frame on these CPUs) and the arm stands still meanwhile, so
# `trajectory` gets more time to see it settle than on a real arm.
CAMERA_RATE = 2.0
FINAL = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED)


def start_robot(graph, tmp_path, board: bool):
    sim_yaml = share_path('xarm_sim_bridge', 'config', 'sim.yaml')
    motion_yaml = share_path('xarm_motion', 'config', 'trajectory.yaml')
    truth = tmp_path / 'sim_camera.yaml'
    g = graph(
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [sim_yaml],
            {
                'camera_rate': CAMERA_RATE,
                'calibration_file': str(truth),
                'calibration_board': board,
            },
        ),
        NodeProcess('xarm_motion', 'trajectory', [motion_yaml], {'settle_timeout': 6.0}),
    )
    return g, truth


def run_calibrate(
    tmp_path, parameters: dict, manual_input: str | None = None, timeout: float = 110.0
) -> tuple[int, str]:
    node = NodeProcess(
        'gnfactor_perception',
        'calibrate',
        (),
        parameters,
        arguments=['--manual'] if manual_input is not None else [],
    )
    t0 = time.monotonic()
    proc = subprocess.run(
        node.command(), input=manual_input or '', capture_output=True, text=True, timeout=timeout
    )
    out = proc.stdout + proc.stderr
    (tmp_path / 'calibrate.log').write_text(out)
    print(f'calibrate: exit {proc.returncode} after {time.monotonic() - t0:.1f} s\n{out}')
    return proc.returncode, out


def pose_error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(B) @ A
    return (
        float(np.linalg.norm(d[:3, 3]) * 1000),
        float(np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude())),
    )


def test_calibration_finds_the_sim_camera(graph, tmp_path):
    g, truth = start_robot(graph, tmp_path, board=True)
    output = tmp_path / 'calibrated.yaml'
    # Ten built-in poses: two more than min_poses, in case one frame is unlucky.
    code, out = run_calibrate(tmp_path, {'output_file': str(output), 'pose_count': 10})
    assert not g.failed(), f'a node died: {g.failed()}\n{read_log(tmp_path, "trajectory")}'
    assert code == 0, out + read_log(tmp_path, 'trajectory')
    assert 'calibration written to' in out and output.is_file()
    t, a = pose_error(load_camera_extrinsics(output), load_camera_extrinsics(truth))
    print(f"recovered camera pose: {t:.2f} mm, {a:.3f} deg from the sim's")
    assert t < 5.0 and a < 0.5, f"camera {t:.2f} mm {a:.3f} deg from the sim's calibration"
    assert out.count(': board found,') >= 8
    assert 'poses: loop residual mean' in out and 'reprojection' in out


def test_degenerate_manual_samples_are_refused(graph, probe, tmp_path):
    """Eight Enter presses with the arm standing still: one pose eight times."""
    start_robot(graph, tmp_path, board=True)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pose_pub = probe.create_publisher(PoseStamped, '/gnfactor/keyframe/pose', reliable)
    grip_pub = probe.create_publisher(JointState, '/gnfactor/keyframe/gripper', reliable)
    statuses: dict[tuple[int, int], int] = {}
    probe.create_subscription(
        GoalStatus,
        '/gnfactor/keyframe/status',
        lambda m: statuses.__setitem__(
            (m.goal_info.stamp.sec, m.goal_info.stamp.nanosec), m.status
        ),
        reliable,
    )
    wait_for(
        lambda: pose_pub.get_subscription_count() > 0 and grip_pub.get_subscription_count() > 0,
        30.0,
        'trajectory subscriptions',
    )
    time.sleep(0.5)
    # The arm shows the board to the camera (the first built-in pose), then stays there.
    config = he.CharucoBoardConfig()
    target = he.look_at_board_poses(
        (0.55, 0.0, 0.22), (1.1, 0.0, 0.55), he.paddle_mount(config), config, count=1
    )[0]
    pose = PoseStamped()
    pose.header.frame_id = 'link_base'
    p, o = pose.pose.position, pose.pose.orientation
    p.x, p.y, p.z = map(float, target[:3, 3])
    o.x, o.y, o.z, o.w = map(float, Rotation.from_matrix(target[:3, :3]).as_quat())
    grip = JointState(name=['gripper_open', 'ignore_collisions'], position=[0.0, 1.0])
    for attempt in range(3):  # a new stamp after an ABORTED (the sim renders while settling)
        pose.header.stamp.sec = 1000 + attempt
        grip.header.stamp = pose.header.stamp
        key = (pose.header.stamp.sec, 0)
        deadline = time.monotonic() + 30.0
        while statuses.get(key) not in FINAL and time.monotonic() < deadline:
            if key not in statuses:  # no status yet: publish again, same stamp
                grip_pub.publish(grip)
                pose_pub.publish(pose)
            time.sleep(1.0)
        if statuses.get(key) == GoalStatus.STATUS_SUCCEEDED:
            break
    assert statuses.get(key) == GoalStatus.STATUS_SUCCEEDED, read_log(tmp_path, 'trajectory')
    output = tmp_path / 'calibrated.yaml'
    code, out = run_calibrate(tmp_path, {'output_file': str(output)}, '\n' * 8 + 'q\n')
    assert code == 2, out
    assert out.count(': board found,') == 8, out
    assert 'calibration refused: degenerate poses: the gripper rotations are all within' in out
    assert 'nothing was written' in out and not output.exists()


def test_no_board_in_view_is_refused_and_nothing_written(graph, tmp_path):
    start_robot(graph, tmp_path, board=False)
    output = tmp_path / 'calibrated.yaml'
    code, out = run_calibrate(tmp_path, {'output_file': str(output)}, '\n\n\nq\n')
    assert code == 2, out
    assert out.count('board not detected: no ChArUco corners found (0 markers)') == 3, out
    assert (
        'calibration refused: board detected in 0 of 3 images, need at least 8 (3 without '
        'the board: poses sample 1, sample 2, sample 3'
    ) in out
    assert 'nothing was written' in out and not output.exists()
