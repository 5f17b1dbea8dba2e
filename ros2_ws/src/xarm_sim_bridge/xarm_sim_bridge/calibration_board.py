"""A textured ChArUco board held by the sim's gripper: the hand-eye calibration target (no ROS).

`attach_calibration_board(world)` adds a thin plate (3 mm, a white margin around the squares)
whose front face carries the image cv2.aruco draws for the board (`CharucoBoardConfig.image`),
fixed to xarm_gripper_base_link by a JOINT_FIXED constraint at `T_tcp_board` (default
`hand_eye.paddle_mount`: held between the fingers, printed face towards tool -y, squares
starting 15 mm beyond link_tcp). The plate has no collision shape: it never touches the
fingers, the table or task objects, and it is not graspable. The front face is a mesh whose
texture coordinates put every board point exactly where the board frame says
(origin = the chessboard's top-left outer corner, x right, y down in the image, z into the
plate), so the sim's ground truth (`board_pose`) and OpenCV's board frame agree.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from gnfactor_perception.hand_eye import CharucoBoardConfig, paddle_mount

from .sim_world import SimWorld

PLATE_THICKNESS = 0.003  # m
PLATE_MARGIN = 0.01  # m of white around the squares
PLATE_MASS = 0.05  # kg
TEXTURE_PIXELS_PER_METRE = 4000.0


@dataclass
class CalibrationBoard:
    """The board body in a SimWorld and where it is mounted."""

    world: SimWorld
    body: int
    constraint: int
    config: CharucoBoardConfig
    T_tcp_board: np.ndarray  # 4x4, m
    texture_path: Path

    def board_pose(self) -> np.ndarray:
        """Return the board frame in link_base (4x4, m) as simulated."""
        pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.world.client)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def remove(self) -> None:
        """Take the board out of the world."""
        c = self.world.client
        pb.removeConstraint(self.constraint, physicsClientId=c)
        pb.removeBody(self.body, physicsClientId=c)


def _plate_mesh(config: CharucoBoardConfig) -> tuple[list, list, list, list]:
    """(vertices, indices, uvs, normals) of the plate in the board frame.

    The front (z = 0, facing -z) maps the texture: texture column u from x, row v from y;
    pybullet's loader flips images vertically (OpenGL rows go up), so v counts up from the
    image's bottom row. The back and the sides sample the white margin.
    """
    w, h = config.size
    m, t = PLATE_MARGIN, PLATE_THICKNESS
    x0, x1, y0, y1 = -m, w + m, -m, h + m
    tw, th = w + 2 * m, h + 2 * m

    def uv(x: float, y: float) -> list[float]:
        return [(x - x0) / tw, 1.0 - (y - y0) / th]

    white = [0.5 * m / tw, 1.0 - 0.5 * m / th]
    vertices, uvs, normals, indices = [], [], [], []

    def quad(corners, normal, tex) -> None:
        base = len(vertices)
        for k, c in enumerate(corners):
            vertices.append(list(c))
            uvs.append(tex[k] if tex is not None else white)
            normals.append(list(normal))
        indices.extend([base, base + 1, base + 2, base, base + 2, base + 3])

    front = [(x0, y0, 0.0), (x0, y1, 0.0), (x1, y1, 0.0), (x1, y0, 0.0)]
    quad(front, (0, 0, -1), [uv(x, y) for x, y, _ in front])
    quad([(x0, y0, t), (x1, y0, t), (x1, y1, t), (x0, y1, t)], (0, 0, 1), None)
    quad([(x0, y0, 0.0), (x1, y0, 0.0), (x1, y0, t), (x0, y0, t)], (0, -1, 0), None)
    quad([(x0, y1, 0.0), (x0, y1, t), (x1, y1, t), (x1, y1, 0.0)], (0, 1, 0), None)
    quad([(x0, y0, 0.0), (x0, y0, t), (x0, y1, t), (x0, y1, 0.0)], (-1, 0, 0), None)
    quad([(x1, y0, 0.0), (x1, y1, 0.0), (x1, y1, t), (x1, y0, t)], (1, 0, 0), None)
    return vertices, indices, uvs, normals


def attach_calibration_board(
    world: SimWorld,
    config: CharucoBoardConfig | None = None,
    T_tcp_board: np.ndarray | None = None,
    texture_dir: str | Path | None = None,
) -> CalibrationBoard:
    """Add the board to `world`, fixed to the gripper at T_tcp_board (4x4 in link_tcp, m).

    Call it from the thread that owns the pybullet client, after the world is built. The
    texture PNG is written to `texture_dir` (default: a new temporary directory).
    """
    config = config or CharucoBoardConfig()
    T_tcp_board = paddle_mount(config) if T_tcp_board is None else np.asarray(T_tcp_board, float)
    c = world.client
    image = config.image(TEXTURE_PIXELS_PER_METRE, PLATE_MARGIN)
    directory = Path(texture_dir) if texture_dir else Path(tempfile.mkdtemp(prefix='charuco_'))
    directory.mkdir(parents=True, exist_ok=True)
    texture_path = directory / 'charuco_board.png'
    if not cv2.imwrite(str(texture_path), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)):
        raise OSError(f'cannot write the board texture to {texture_path}')
    vertices, indices, uvs, normals = _plate_mesh(config)
    visual = pb.createVisualShape(
        pb.GEOM_MESH,
        vertices=vertices,
        indices=indices,
        uvs=uvs,
        normals=normals,
        rgbaColor=[1, 1, 1, 1],
        physicsClientId=c,
    )
    T_base_board = world.tcp_pose() @ T_tcp_board
    orn = _quaternion(T_base_board[:3, :3])
    body = pb.createMultiBody(
        PLATE_MASS, -1, visual, T_base_board[:3, 3].tolist(), orn, physicsClientId=c
    )
    # Without a collision shape pybullet gives the body zero inertia, which it treats as
    # infinite: the board would keep its orientation. A plate's inertia (about its centre).
    w, h = (s + 2 * PLATE_MARGIN for s in config.size)
    t = PLATE_THICKNESS
    pb.changeDynamics(
        body,
        -1,
        localInertiaDiagonal=[
            PLATE_MASS / 12 * (h * h + t * t),
            PLATE_MASS / 12 * (w * w + t * t),
            PLATE_MASS / 12 * (w * w + h * h),
        ],
        physicsClientId=c,
    )
    texture = pb.loadTexture(str(texture_path), physicsClientId=c)
    pb.changeVisualShape(
        body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=c
    )
    # Constraint frames are relative to the parent link's centre of mass (as in the grasp).
    parent = pb.getLinkState(
        world.robot, world.tcp_parent, computeForwardKinematics=True, physicsClientId=c
    )
    T_com = np.eye(4)
    T_com[:3, :3] = np.array(pb.getMatrixFromQuaternion(parent[1])).reshape(3, 3)
    T_com[:3, 3] = parent[0]
    T_com_board = np.linalg.inv(T_com) @ T_base_board
    constraint = pb.createConstraint(
        world.robot,
        world.tcp_parent,
        body,
        -1,
        pb.JOINT_FIXED,
        [0, 0, 0],
        parentFramePosition=T_com_board[:3, 3].tolist(),
        childFramePosition=[0, 0, 0],
        parentFrameOrientation=_quaternion(T_com_board[:3, :3]),
        physicsClientId=c,
    )
    pb.changeConstraint(constraint, maxForce=20, physicsClientId=c)
    return CalibrationBoard(world, body, constraint, config, T_tcp_board, texture_path)


def _quaternion(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()
