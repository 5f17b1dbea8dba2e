"""The pybullet scene: the arm tracks targets, FK agrees with Pinocchio, a grasp holds."""

import numpy as np
import pybullet as pb
import pytest

from xarm_sim_bridge.sim_world import HOME_JOINTS, SimConfig, SimWorld


@pytest.fixture
def world():
    w = SimWorld(SimConfig())
    yield w
    w.close()


def test_home_tcp_and_position_tracking(world):
    np.testing.assert_allclose(world.tcp_pose()[:3, 3], [0.35, 0.0, 0.30], atol=1e-3)
    target = np.array(HOME_JOINTS) + np.array([0.3, 0.2, -0.2, 0.1, 0.1, 0.5])
    world.set_arm_targets(target)
    world.step(800)
    _, q, v = world.joint_state()
    np.testing.assert_allclose(q[:6], target, atol=2e-3)
    assert np.max(np.abs(v)) < 1e-2


def test_grasped_block_stays_in_the_fingers_while_the_arm_moves(world):
    from xarm_motion.kinematics import ArmKinematics  # same TCP model as the motion node

    kin = ArmKinematics()
    half = 0.02
    shape = pb.createCollisionShape(
        pb.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=world.client
    )
    block = world.add_object(
        pb.createMultiBody(0.05, shape, -1, [0.4, 0.0, half], physicsClientId=world.client)
    )
    down = np.diag([1.0, -1.0, -1.0])

    def move_to(position, steps=800):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = down, position
        _, q, _ = world.joint_state()
        result = kin.solve(T, q[:6])
        assert result.success
        world.set_arm_targets(result.q)
        world.step(steps)

    move_to([0.4, 0.0, 0.15])
    move_to([0.4, 0.0, half])
    world.set_gripper_target(0.85)
    world.step(600)
    assert world.grasped_object == block

    def block_in_tcp():
        pos, _ = pb.getBasePositionAndOrientation(block, physicsClientId=world.client)
        return np.linalg.inv(world.tcp_pose()) @ np.append(pos, 1.0)

    held = block_in_tcp()
    assert np.linalg.norm(held[:2]) < 0.01, f'block not centred between the fingers: {held}'
    move_to([0.35, 0.15, 0.25])
    pos, _ = pb.getBasePositionAndOrientation(block, physicsClientId=world.client)
    assert pos[2] > 0.2, 'block was not lifted'
    np.testing.assert_allclose(block_in_tcp(), held, atol=2e-3)  # did not slip
    world.set_gripper_target(0.0)
    world.step(800)
    assert world.grasped_object is None
    pos, _ = pb.getBasePositionAndOrientation(block, physicsClientId=world.client)
    assert pos[2] < 0.05, 'released block should fall to the table'


def test_render_model_has_the_kinematics_of_pybullets_urdf(world):
    # The decimated render model must not change the robot: same link frames for random joints.
    from pathlib import Path

    import pybullet_data

    original = pb.loadURDF(
        str(Path(pybullet_data.getDataPath()) / 'xarm' / 'xarm6_with_gripper.urdf'),
        [0, 0, 0],
        useFixedBase=True,
        physicsClientId=world.client,
    )
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-2, 2, 6)
        for body in (world.robot, original):
            for idx, value in zip(world.arm, q):
                pb.resetJointState(body, idx, value, physicsClientId=world.client)
        for link in range(pb.getNumJoints(original, physicsClientId=world.client)):
            a = pb.getLinkState(
                world.robot, link, computeForwardKinematics=True, physicsClientId=world.client
            )
            b = pb.getLinkState(
                original, link, computeForwardKinematics=True, physicsClientId=world.client
            )
            np.testing.assert_allclose(a[4], b[4], atol=1e-9)
            np.testing.assert_allclose(a[5], b[5], atol=1e-9)


def test_drive_joint_is_read_within_the_grippers_stroke(world):
    # A finger pushed past the joint limit by a contact reads as the limit, as a real gripper
    # reports it; act refuses a reading outside it (and then never acts).
    for physical, reported in ((1.05, 0.85), (-0.2, 0.0), (0.4, 0.4)):
        pb.resetJointState(world.robot, world.drive, physical, 0.0, physicsClientId=world.client)
        names, q, _ = world.joint_state()
        assert names[-1] == 'drive_joint' and q[-1] == pytest.approx(reported)
