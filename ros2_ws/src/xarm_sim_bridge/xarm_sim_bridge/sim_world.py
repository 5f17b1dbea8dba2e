"""The pybullet scene: the xArm6 with gripper on a table, and RGB-D cameras (no ROS).

World frame = link_base (the robot base sits at the origin on the table top, z = 0).
Grasping works as in RLBench: when the closing fingers touch an object on both sides, the
object is attached to the gripper with a fixed constraint; opening releases it. Each object is
registered with the links that may be grasped: the base (-1) of a free block, the handle link
of an articulated body (a drawer or tap handle is then held by a fixed constraint to that link,
so the arm pulls or turns it along its joint), or none (buttons, pushed blocks). The five
mimic joints of the gripper follow drive_joint by position control every step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet as pb
import pybullet_data

from gnfactor_common.contract import (
    GRIPPER_CLOSED,
    GRIPPER_JOINT,
    XARM6_JOINTS,
    XARM_GRIPPER_STATE_JOINTS,
)

from .camera_model import PinholeCamera

ARM_JOINTS = XARM6_JOINTS
MIMIC_JOINTS = tuple(j for j in XARM_GRIPPER_STATE_JOINTS if j != GRIPPER_JOINT)
FINGER_LINKS = ('left_finger', 'right_finger')
TCP_PARENT_LINK = 'xarm_gripper_base_link'
TCP_OFFSET = np.array([0.0, 0.0, 0.172])
# TCP 0.35 m in front of the base, 0.3 m above the table, tool z pointing down.
HOME_JOINTS = (0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0)
# pybullet's xArm6 + gripper with visual meshes decimated to 10% (tools/make_render_model.py):
# same kinematics, ~8x cheaper to render.
RENDER_URDF = Path(__file__).resolve().parent / 'robot' / 'xarm6_with_gripper.urdf'
RELEASE_BELOW = 0.3  # drive_joint target under which a grasped object is released, rad


@dataclass
class SimConfig:
    """Physics and robot settings of the scene."""

    physics_timestep: float = 1.0 / 400.0  # s
    urdf_path: str = ''  # '' = RENDER_URDF
    home_joints: Sequence[float] = HOME_JOINTS
    arm_max_force: float = 300.0  # N m, position-control effort (a real xArm is stiff)
    gripper_max_force: float = 40.0
    table_extent: Sequence[float] = (1.4, 1.6)  # m, x and y size of the table top
    table_centre_x: float = 0.4  # m
    cameras: dict = field(default_factory=dict)  # name -> PinholeCamera


class SimWorld:
    """One pybullet DIRECT client with the arm, the table and the objects of a task."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.client = pb.connect(pb.DIRECT)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pb.setTimeStep(config.physics_timestep, physicsClientId=self.client)
        urdf = config.urdf_path or str(RENDER_URDF)
        self.robot = pb.loadURDF(
            urdf,
            [0, 0, 0],
            useFixedBase=True,
            flags=pb.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS,
            physicsClientId=self.client,
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.arm = [self.joint_index[j] for j in ARM_JOINTS]
        limits = [
            pb.getJointInfo(self.robot, i, physicsClientId=self.client)[8:10] for i in self.arm
        ]
        #: (lower, upper) of joint1..6 from the URDF, rad.
        self.arm_limits = (np.array([lo for lo, _ in limits]), np.array([hi for _, hi in limits]))
        self.drive = self.joint_index[GRIPPER_JOINT]
        self.mimic = [self.joint_index[j] for j in MIMIC_JOINTS]
        self.fingers = [self.link_index[name] for name in FINGER_LINKS]
        self.tcp_parent = self.link_index[TCP_PARENT_LINK]
        self.cameras: dict[str, PinholeCamera] = dict(config.cameras)
        self._build_table()
        self.objects: list[int] = []
        self._grasp_links: dict[int, frozenset[int]] = {}
        self._grasp_constraint: int | None = None
        self._grasped: tuple[int, int] | None = None
        self.gripper_target = 0.0
        self.reset()

    # --- scene ----------------------------------------------------------------------------
    def _build_table(self) -> None:
        c = self.client
        half = [self.config.table_extent[0] / 2, self.config.table_extent[1] / 2, 0.025]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        visual = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.62, 0.5, 0.38, 1], physicsClientId=c
        )
        self.table = pb.createMultiBody(
            0, shape, visual, [self.config.table_centre_x, 0, -0.025], physicsClientId=c
        )

    def add_object(self, body: int, grasp_links: Sequence[int] = (-1,)) -> int:
        """Register a body created by a task (removed by clear_objects).

        grasp_links: the body's links the gripper may attach to (-1 = the base; () = none).
        """
        self.objects.append(body)
        self._grasp_links[body] = frozenset(grasp_links)
        return body

    def clear_objects(self) -> None:
        """Remove every task object (and any grasp of one)."""
        self._release()
        for body in self.objects:
            pb.removeBody(body, physicsClientId=self.client)
        self.objects = []
        self._grasp_links = {}

    def reset(self, arm_joints: Sequence[float] | None = None) -> None:
        """Arm to `arm_joints` (default home), gripper open, at rest; motors hold there."""
        q = list(arm_joints if arm_joints is not None else self.config.home_joints)
        self._release()
        for idx, value in zip(self.arm, q):
            pb.resetJointState(self.robot, idx, value, 0.0, physicsClientId=self.client)
        for idx in [self.drive, *self.mimic]:
            pb.resetJointState(self.robot, idx, 0.0, 0.0, physicsClientId=self.client)
        self.set_arm_targets(q)
        self.gripper_target = 0.0

    # --- control --------------------------------------------------------------------------
    def set_arm_targets(
        self, positions: Sequence[float], velocities: Sequence[float] | None = None
    ) -> None:
        """Position-control targets for joint1..6 (rad, rad/s feed-forward)."""
        kwargs = {}
        if velocities is not None:
            kwargs['targetVelocities'] = list(velocities)
        pb.setJointMotorControlArray(
            self.robot,
            self.arm,
            pb.POSITION_CONTROL,
            targetPositions=list(positions),
            forces=[self.config.arm_max_force] * len(self.arm),
            positionGains=[0.3] * 6,
            velocityGains=[1.0] * 6,
            physicsClientId=self.client,
            **kwargs,
        )

    def set_gripper_target(self, position: float) -> None:
        """drive_joint target (0 = open, 0.85 = closed, rad); the mimic joints follow."""
        self.gripper_target = float(np.clip(position, 0.0, GRIPPER_CLOSED))

    def step(self, substeps: int = 1) -> None:
        """Advance physics by `substeps` physics time steps."""
        c = self.client
        for _ in range(substeps):
            drive = pb.getJointState(self.robot, self.drive, physicsClientId=c)[0]
            pb.setJointMotorControl2(
                self.robot,
                self.drive,
                pb.POSITION_CONTROL,
                targetPosition=self.gripper_target,
                force=self.config.gripper_max_force,
                maxVelocity=2.0,
                physicsClientId=c,
            )
            pb.setJointMotorControlArray(
                self.robot,
                self.mimic,
                pb.POSITION_CONTROL,
                targetPositions=[drive] * len(self.mimic),
                forces=[self.config.gripper_max_force] * len(self.mimic),
                physicsClientId=c,
            )
            pb.stepSimulation(physicsClientId=c)
            self._update_grasp()

    def _update_grasp(self) -> None:
        if self._grasped is not None:
            if self.gripper_target < RELEASE_BELOW:
                self._release()
            return
        if self.gripper_target <= RELEASE_BELOW:
            return
        touching = []
        for link in self.fingers:
            contacts = pb.getContactPoints(
                bodyA=self.robot, linkIndexA=link, physicsClientId=self.client
            )
            touching.append(
                {(c[2], c[4]) for c in contacts if c[4] in self._grasp_links.get(c[2], ())}
            )
        both = touching[0] & touching[1]
        if both:
            self._attach(*min(both))

    def _attach(self, body: int, link: int = -1) -> None:
        c = self.client
        parent = pb.getLinkState(
            self.robot, self.tcp_parent, computeForwardKinematics=True, physicsClientId=c
        )
        if link == -1:
            obj_pos, obj_orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        else:  # a link's centre-of-mass frame, like the base's
            obj_pos, obj_orn = pb.getLinkState(
                body, link, computeForwardKinematics=True, physicsClientId=c
            )[:2]
        # Constraint frames are relative to the links' centres of mass (state[0], state[1]),
        # not their URDF frames: the gripper base's inertial origin is 4.8 cm up its z.
        inv_pos, inv_orn = pb.invertTransform(parent[0], parent[1])
        rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
        self._grasp_constraint = pb.createConstraint(
            self.robot,
            self.tcp_parent,
            body,
            link,
            pb.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=rel_pos,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_orn,
            physicsClientId=c,
        )
        pb.changeConstraint(self._grasp_constraint, maxForce=200, physicsClientId=c)
        self._grasped = (body, link)

    def _release(self) -> None:
        if self._grasp_constraint is not None:
            pb.removeConstraint(self._grasp_constraint, physicsClientId=self.client)
        self._grasp_constraint = None
        self._grasped = None

    @property
    def grasped_object(self) -> int | None:
        """Return the pybullet body id of the object held by the gripper, if any."""
        return None if self._grasped is None else self._grasped[0]

    @property
    def grasped_link(self) -> tuple[int, int] | None:
        """(body id, link index; -1 = base) held by the gripper, if any."""
        return self._grasped

    # --- state ----------------------------------------------------------------------------
    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, positions rad, velocities rad/s) of joint1..6 and drive_joint.

        drive_joint is read within its stroke, 0 .. GRIPPER_CLOSED (the URDF's limits), as a real
        gripper reports it: contacts can push pybullet's joint past its limit (1.05 rad seen,
        closed on turn_tap's handle), a reading act refuses as implausible, so that it waited for
        a valid /joint_states until the episode timed out.
        """
        idx = [*self.arm, self.drive]
        states = pb.getJointStates(self.robot, idx, physicsClientId=self.client)
        q = np.array([s[0] for s in states])
        q[-1] = min(max(q[-1], 0.0), GRIPPER_CLOSED)
        return ([*ARM_JOINTS, GRIPPER_JOINT], q, np.array([s[1] for s in states]))

    def tcp_pose(self) -> np.ndarray:
        """link_tcp in link_base (4x4, m) as simulated."""
        state = pb.getLinkState(
            self.robot, self.tcp_parent, computeForwardKinematics=True, physicsClientId=self.client
        )
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        T[:3, 3] = np.array(state[4]) + T[:3, :3] @ TCP_OFFSET
        return T

    def render(self, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 HxWx3, depth float32 HxW metres, 0 = no hit) seen by `camera`."""
        _, _, rgba, depth, _ = pb.getCameraImage(
            camera.width,
            camera.height,
            viewMatrix=camera.view_matrix(),
            projectionMatrix=camera.projection_matrix(),
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3]
        z = camera.depth_from_buffer(np.asarray(depth).reshape(camera.height, camera.width))
        return np.ascontiguousarray(rgb), z

    def close(self) -> None:
        """Disconnect the pybullet client."""
        if self.client is not None:
            pb.disconnect(self.client)
            self.client = None
