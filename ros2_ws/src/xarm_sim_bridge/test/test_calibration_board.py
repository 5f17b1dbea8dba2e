"""The sim's ChArUco board: held where it is mounted, seen by the camera where it really is."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from gnfactor_perception import hand_eye as he
from gnfactor_perception.calibration import look_at
from xarm_motion.kinematics import ArmKinematics
from xarm_sim_bridge.calibration_board import attach_calibration_board
from xarm_sim_bridge.camera_model import PinholeCamera
from xarm_sim_bridge.sim_world import SimConfig, SimWorld

CAMERA = (1.1, 0.0, 0.55)


@pytest.fixture(scope='module')
def scene(tmp_path_factory):
    world = SimWorld(SimConfig())
    board = attach_calibration_board(world, texture_dir=tmp_path_factory.mktemp('board'))
    yield world, board
    world.close()


def _error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(B) @ A
    return (
        float(np.linalg.norm(d[:3, 3]) * 1000),
        float(np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude())),
    )


def _go(world: SimWorld, q: np.ndarray, steps: int = 200) -> None:
    world.reset(q)
    world.step(steps)


def test_board_follows_the_gripper_rigidly_without_dragging_the_arm(scene):
    world, board = scene
    kin = ArmKinematics()
    poses = he.look_at_board_poses(
        (0.55, 0.0, 0.22), CAMERA, board.T_tcp_board, board.config, count=4
    )
    q = world.joint_state()[1][:6]
    for target in poses:
        ik = kin.solve(target, q)
        assert ik.success
        q = ik.q
        _go(world, q)  # a teleport: the board catches up through its constraint
        measured = world.joint_state()[1][:6]
        assert np.max(np.abs(measured - q)) < 2e-3, 'the board pulled the arm off its target'
        t, a = _error(board.board_pose(), world.tcp_pose() @ board.T_tcp_board)
        assert t < 0.05 and a < 0.01, f'board {t:.3f} mm {a:.4f} deg off its mount'
    assert not pb.getContactPoints(bodyA=board.body, physicsClientId=world.client)
    assert board.texture_path.is_file()


def test_the_camera_sees_the_board_at_its_true_pose(scene):
    world, board = scene
    cam = PinholeCamera.centred(640, 480, 615.0, look_at(CAMERA, (0.45, 0.0, 0.05)))
    kin = ArmKinematics()
    target = he.look_at_board_poses(
        (0.55, 0.0, 0.22), CAMERA, board.T_tcp_board, board.config, count=1
    )[0]
    _go(world, kin.solve(target, world.joint_state()[1][:6]).q)
    rgb, _ = world.render(cam)
    obs = he.detect_board(rgb, board.config, cam.K)
    assert len(obs.ids) == 24 and obs.reprojection_rms < 0.6
    truth = np.linalg.inv(cam.T_base_optical) @ board.board_pose()
    t, a = _error(obs.T_optical_board, truth)
    # PnP on a 25 cm board at 0.6 m: depth and tilt are its least certain parts.
    assert t < 3.0 and a < 1.0, f'board seen {t:.2f} mm {a:.2f} deg from where it is'
    # The printed face is the one towards the camera, not the mirrored back.
    assert np.dot(truth[:3, 2], truth[:3, 3]) > 0
