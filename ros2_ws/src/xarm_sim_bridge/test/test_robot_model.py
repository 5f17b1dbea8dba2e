"""The TF model (xarm_sim_bridge.robot_model): URDF tree, per-joint transforms, camera frames.

Checked against independent implementations: Pinocchio's URDF parser and FK (every link),
xarm_motion's ArmKinematics (link_tcp, built from pybullet_data's original URDF, not ours),
scipy's rotations, and realsense2_camera's optical rotation RPY(-pi/2, 0, -pi/2).
"""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from xarm_sim_bridge import robot_model as rm
from xarm_sim_bridge.robot_model import (
    JointStateError,
    RobotModel,
    RobotModelError,
    camera_transforms,
    joint_positions,
    matrix_quaternion,
)

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
ROS_URDF = PACKAGE_ROOT / rm.ROS_URDF_RELATIVE
ARM = ('joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6')
MIMICS = (
    'left_finger_joint',
    'left_inner_knuckle_joint',
    'right_outer_knuckle_joint',
    'right_finger_joint',
    'right_inner_knuckle_joint',
)


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(ROS_URDF.read_text())


def random_arm(rng) -> dict:
    return {name: float(q) for name, q in zip(ARM, rng.uniform(-2.0, 2.0, 6))}


def test_committed_ros_urdf_is_generated_from_the_render_urdf():
    # Fails when someone edits one URDF and not the other: run tools/make_ros_urdf.py.
    assert ROS_URDF.read_text() == rm.ros_urdf_text(rm.RENDER_URDF.read_text()), (
        'urdf/xarm6_with_gripper.urdf is stale: python tools/make_ros_urdf.py'
    )


def test_every_mesh_is_a_package_uri_to_a_shipped_file():
    uris = rm.mesh_uris(ROS_URDF.read_text())
    assert len(uris) == len(rm.mesh_uris(rm.RENDER_URDF.read_text())) > 20
    prefix = f'package://{rm.PACKAGE}/{rm.MESHES_SHARE_DIR}/'
    for uri in uris:
        assert uri.startswith(prefix), uri
        # setup.py installs xarm_sim_bridge/robot/meshes/X as share/xarm_sim_bridge/meshes/X
        assert (rm.RENDER_URDF.parent / 'meshes' / uri[len(prefix) :]).is_file(), uri


def test_the_installed_share_holds_the_urdf_and_every_mesh():
    ament = pytest.importorskip('ament_index_python.packages')
    try:
        share = Path(ament.get_package_share_directory(rm.PACKAGE))
    except ament.PackageNotFoundError:
        pytest.skip('xarm_sim_bridge is not installed (colcon build first)')
    text = (share / rm.ROS_URDF_RELATIVE).read_text()
    assert text == ROS_URDF.read_text(), 'installed URDF is older than the source: rebuild'
    for uri in rm.mesh_uris(text):
        assert (share / uri[len(f'package://{rm.PACKAGE}/') :]).is_file(), uri


def test_ros_urdf_adds_link_tcp_at_172_mm_and_refuses_bad_input():
    text = rm.ros_urdf_text(rm.RENDER_URDF.read_text())
    fixed = {child: (parent, T) for parent, child, T in RobotModel(text).fixed_transforms()}
    parent, T = fixed['link_tcp']
    assert parent == 'xarm_gripper_base_link'
    np.testing.assert_allclose(T, rm.homogeneous(None, (0, 0, 0.172)), atol=1e-12)
    with pytest.raises(RobotModelError, match='already has link_tcp'):
        rm.ros_urdf_text(text)
    with pytest.raises(RobotModelError, match='no link xarm_gripper_base_link'):
        rm.ros_urdf_text('<robot name="r"><link name="a"/></robot>')


def test_every_link_pose_equals_pinocchio(model):
    pin_model = pin.buildModelFromUrdf(str(ROS_URDF))
    data = pin_model.createData()
    rng = np.random.default_rng(1)
    for _ in range(20):
        positions = random_arm(rng)
        positions['drive_joint'] = float(rng.uniform(0.0, 0.85))
        resolved = model.resolve_positions(positions)
        q = pin.neutral(pin_model)
        for name, value in resolved.items():
            q[pin_model.joints[pin_model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(pin_model, data, q)
        poses = model.link_poses(positions)
        assert set(poses) == set(model.links)
        for link, T in poses.items():
            expected = data.oMf[pin_model.getFrameId(link, pin.BODY)].homogeneous
            np.testing.assert_allclose(T, expected, atol=1e-9, err_msg=link)


def test_link_tcp_equals_xarm_motion_fk_from_pybullets_original_urdf(model):
    from xarm_motion.kinematics import ArmKinematics

    kin = ArmKinematics()  # default_urdf_path(): pybullet_data's xarm6_with_gripper.urdf
    ours = ArmKinematics(ROS_URDF)  # the motion nodes' urdf_path may name this file too
    rng = np.random.default_rng(2)
    for _ in range(50):
        positions = random_arm(rng)
        poses = model.link_poses(positions)
        T = np.linalg.inv(poses['link_base']) @ poses['link_tcp']
        q = [positions[n] for n in ARM]
        np.testing.assert_allclose(T, kin.fk(q), atol=1e-9)
        np.testing.assert_allclose(T, ours.fk(q), atol=1e-9)


def test_moving_transforms_follow_the_mimic_tags_and_name_only_given_joints(model):
    moving = {
        child: (parent, T)
        for parent, child, T in model.moving_transforms(
            {**dict.fromkeys(ARM, 0.3), 'drive_joint': 0.5}
        )
    }
    assert len(moving) == 12
    assert moving['left_finger'][0] == 'left_outer_knuckle'
    resolved = model.resolve_positions({'drive_joint': 0.5})
    assert resolved == {'drive_joint': 0.5, **dict.fromkeys(MIMICS, 0.5)}
    # A mimic joint named in the input keeps its own value (robot_state_publisher's rule).
    assert (
        model.resolve_positions({'drive_joint': 0.5, 'left_finger_joint': 0.1})['left_finger_joint']
        == 0.1
    )
    # Without drive_joint no gripper transform is published; unknown names are ignored.
    arm_only = [
        child for _, child, _ in model.moving_transforms({**dict.fromkeys(ARM, 0.0), 'elbow': 1.0})
    ]
    assert arm_only == ['link1', 'link2', 'link3', 'link4', 'link5', 'link6']
    joint = model.joints['left_finger_joint']
    np.testing.assert_allclose(
        moving['left_finger'][1],
        joint.origin @ rm.homogeneous(rm.axis_angle_matrix([-1, 0, 0], 0.5)),
    )


def test_fixed_transforms_are_the_urdfs_fixed_joints(model):
    edges = {(p, c) for p, c, _ in model.fixed_transforms()}
    assert edges == {
        ('world', 'link_base'),
        ('link6', 'xarm_gripper_base_link'),
        ('xarm_gripper_base_link', 'link_tcp'),
    }
    assert model.root == 'world'
    assert set(model.movable_joints) == {*ARM, 'drive_joint', *MIMICS}


def test_joint_positions_refuses_bad_joint_states(model):
    joints = model.movable_joints
    assert joint_positions(['joint1', 'other'], [0.5, float('nan')], joints) == {'joint1': 0.5}
    with pytest.raises(JointStateError, match='name has 2 entries but position has 1') as err:
        joint_positions(['joint1', 'joint2'], [0.5], joints)
    assert err.value.problem == 'lengths'
    with pytest.raises(JointStateError, match=r"non-finite position of \['joint2'\]"):
        joint_positions(['joint1', 'joint2'], [0.5, float('inf')], joints)
    with pytest.raises(JointStateError, match='more than once'):
        joint_positions(['joint1', 'joint1'], [0.5, 0.6], joints)


def test_camera_chain_ends_at_the_calibrated_optical_frame():
    rng = np.random.default_rng(3)
    T_base_optical = rm.homogeneous(
        Rotation.random(random_state=4).as_matrix(), rng.uniform(-1, 1, 3)
    )
    edges = camera_transforms(T_base_optical)
    assert [(p, c) for p, c, _ in edges] == [
        ('link_base', 'camera_link'),
        ('camera_link', 'camera_color_frame'),
        ('camera_color_frame', 'camera_color_optical_frame'),
    ]
    np.testing.assert_allclose(edges[0][2] @ edges[1][2] @ edges[2][2], T_base_optical, atol=1e-12)
    np.testing.assert_allclose(edges[1][2], np.eye(4))  # colour frame = camera_link (sim)
    # realsense2_camera's optical rotation: optical z = camera x (forward), optical x = -y
    # (right), optical y = -z (down); the same as its setRPY(-pi/2, 0, -pi/2).
    R = edges[2][2][:3, :3]
    np.testing.assert_allclose(R, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(R, rm.rpy_matrix(-np.pi / 2, 0, -np.pi / 2), atol=1e-12)
    # On the robot: the driver's own colour extrinsics below camera_link, only the base edge here.
    T_link_color = rm.homogeneous(Rotation.from_euler('z', 0.01).as_matrix(), (0, 0.015, 0))
    robot = camera_transforms(T_base_optical, T_link_color=T_link_color, optical_frames=False)
    assert len(robot) == 1
    np.testing.assert_allclose(
        robot[0][2] @ T_link_color @ rm.optical_from_frame(), T_base_optical, atol=1e-12
    )


def test_matrix_quaternion_round_trips_including_half_turns():
    rotations = list(Rotation.random(200, random_state=5)) + [
        Rotation.from_rotvec(np.pi * np.array(a)) for a in ([1, 0, 0], [0, 1, 0], [0, 0, 1])
    ]
    for r in rotations:
        q = matrix_quaternion(r.as_matrix())
        assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(rm.quaternion_matrix(q), r.as_matrix(), atol=1e-12)


@pytest.mark.parametrize(
    'urdf, message',
    [
        (
            '<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="floating">'
            '<parent link="a"/><child link="b"/></joint></robot>',
            "type 'floating' is not supported",
        ),
        (
            '<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
            '<joint name="j" type="fixed"><parent link="a"/><child link="c"/></joint>'
            '<joint name="k" type="fixed"><parent link="b"/><child link="c"/></joint></robot>',
            'link c has two parent joints',
        ),
        (
            '<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
            '<parent link="a"/><child link="b"/><mimic joint="nope"/></joint></robot>',
            'mimics unknown joint nope',
        ),
        (
            '<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
            '<origin xyz="0 nan 0"/><parent link="a"/><child link="b"/></joint></robot>',
            'expected 3 finite numbers',
        ),
        ('<robot', 'not XML'),
    ],
)
def test_unusable_urdfs_are_refused_with_the_reason(urdf, message):
    with pytest.raises(RobotModelError, match=message):
        RobotModel(urdf)
