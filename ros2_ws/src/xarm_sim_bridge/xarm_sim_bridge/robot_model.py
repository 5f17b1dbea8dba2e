"""The robot model for TF: a URDF's joint tree, per-joint transforms, the camera frames (no ROS).

What robot_state_publisher does, in plain Python (its src/robot_state_publisher.cpp, Jazzy):
every movable joint gives the transform of its child link in its parent link for the joint's
position (`moving_transforms`, published on /tf), every fixed joint a constant one
(`fixed_transforms`, /tf_static); a joint with a <mimic> tag follows its master joint
(position = multiplier * master + offset) unless the joint state names it itself.

Units and frames: metres, radians, 4x4 homogeneous matrices T_parent_child (a point in the
child frame maps to the parent frame as p_parent = T @ p_child), frame names = URDF link names.

The camera (`camera_transforms`) follows realsense2_camera's frame conventions
(realsense-ros ros2-master, realsense2_camera/src/tfs.cpp `calcAndAppendTransformMsgs`,
src/parameters.cpp `base_frame_id`): `<camera_name>_link` (x forward, y left, z up) ->
`<camera_name>_color_frame` (same axes, the colour sensor's extrinsics) ->
`<camera_name>_color_optical_frame` (x right, y down, z forward; the rotation
RPY(-pi/2, 0, -pi/2), quaternion xyzw (-0.5, 0.5, -0.5, 0.5), no translation).

The ROS URDF (`ros_urdf_text`): the sim's render URDF (robot/xarm6_with_gripper.urdf, mesh
paths relative to it, which pybullet loads) with every mesh path turned into a
package://xarm_sim_bridge/meshes/... URI and link_tcp added (xarm_gripper_base_link + 0.172 m
along z, as xarm_ros2 defines it). tools/make_ros_urdf.py writes it to urdf/; a test checks that
the committed file is what this function makes.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

PACKAGE = 'xarm_sim_bridge'
#: The render URDF pybullet loads (mesh paths relative to it).
RENDER_URDF = Path(__file__).resolve().parent / 'robot' / 'xarm6_with_gripper.urdf'
#: Where the ROS URDF lies in the package source and in its installed share directory.
ROS_URDF_RELATIVE = Path('urdf') / 'xarm6_with_gripper.urdf'
#: The meshes' install folder under share/<package>/ (package://xarm_sim_bridge/meshes/...).
MESHES_SHARE_DIR = 'meshes'
TCP_LINK = 'link_tcp'
TCP_PARENT_LINK = 'xarm_gripper_base_link'
TCP_OFFSET = (0.0, 0.0, 0.172)  # m, in xarm_gripper_base_link
#: camera_color_frame <- camera_color_optical_frame (realsense2_camera's quaternion_optical).
OPTICAL_QUATERNION_XYZW = (-0.5, 0.5, -0.5, 0.5)
MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')


class RobotModelError(ValueError):
    """A URDF this module cannot use (unknown joint type, a link with two parents, ...)."""


class JointStateError(ValueError):
    """A JointState that cannot be used; `problem` is a short key for log throttling."""

    def __init__(self, problem: str, message: str) -> None:
        super().__init__(message)
        self.problem = problem


@dataclass(frozen=True)
class Mimic:
    """<mimic joint= multiplier= offset=>: position = multiplier * master + offset."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Joint:
    """One URDF joint: origin T_parent_jointframe (4x4, m), unit axis in the joint frame."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    mimic: Mimic | None = None

    def transform(self, position: float = 0.0) -> np.ndarray:
        """T_parent_child (4x4, m) at `position` (rad for revolute/continuous, m for prismatic)."""
        if self.type in ('revolute', 'continuous'):
            motion = np.eye(4)
            motion[:3, :3] = axis_angle_matrix(self.axis, position)
            return self.origin @ motion
        if self.type == 'prismatic':
            motion = np.eye(4)
            motion[:3, 3] = self.axis * position
            return self.origin @ motion
        return self.origin.copy()


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy (fixed axes x, then y, then z; rad) as 3x3 rotation: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by `angle` (rad) about the unit vector `axis` (Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def quaternion_matrix(xyzw: Sequence[float]) -> np.ndarray:
    """3x3 rotation of a unit quaternion (x, y, z, w); normalised first."""
    x, y, z, w = np.asarray(xyzw, float) / np.linalg.norm(xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quaternion(R: np.ndarray) -> np.ndarray:
    """Return the unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def homogeneous(
    rotation: np.ndarray | None = None, translation: Sequence[float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """4x4 from a 3x3 rotation (identity if None) and a translation (m)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def _floats(text: str | None, n: int, default: Sequence[float], where: str) -> np.ndarray:
    if text is None:
        return np.array(default, float)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = np.array([])
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise RobotModelError(f'{where}: expected {n} finite numbers, got {text!r}')
    return values


class RobotModel:
    """The joint tree of a URDF: `joints` in file order, parent/child link names."""

    def __init__(self, urdf_text: str) -> None:
        try:
            root = ET.fromstring(urdf_text)
        except ET.ParseError as exc:
            raise RobotModelError(f'the URDF is not XML: {exc}') from None
        if root.tag != 'robot':
            raise RobotModelError(f'the URDF root element is <{root.tag}>, not <robot>')
        self.name = root.get('name', '')
        self.links = [link.get('name') for link in root.findall('link')]
        self.joints: dict[str, Joint] = {}
        parents: dict[str, str] = {}
        for element in root.findall('joint'):
            joint = self._joint(element)
            if joint.child in parents:
                raise RobotModelError(
                    f'link {joint.child} has two parent joints '
                    f'({parents[joint.child]}, {joint.name})'
                )
            parents[joint.child] = joint.name
            self.joints[joint.name] = joint
        for joint in self.joints.values():
            if joint.mimic and joint.mimic.joint not in self.joints:
                raise RobotModelError(
                    f'joint {joint.name} mimics unknown joint {joint.mimic.joint}'
                )
        roots = [link for link in self.links if link not in parents]
        if len(roots) != 1:
            raise RobotModelError(f'the URDF must have one root link, found {roots}')
        self.root = roots[0]

    @staticmethod
    def _joint(element: ET.Element) -> Joint:
        name = element.get('name', '')
        kind = element.get('type', '')
        where = f'joint {name}'
        if kind not in (*MOVABLE_TYPES, 'fixed'):
            raise RobotModelError(
                f'{where}: type {kind!r} is not supported (revolute, continuous, prismatic, fixed)'
            )
        parent, child = element.find('parent'), element.find('child')
        if parent is None or child is None:
            raise RobotModelError(f'{where}: needs <parent link=> and <child link=>')
        origin = element.find('origin')
        xyz = _floats(origin.get('xyz') if origin is not None else None, 3, (0, 0, 0), where)
        rpy = _floats(origin.get('rpy') if origin is not None else None, 3, (0, 0, 0), where)
        axis_el = element.find('axis')
        axis = _floats(axis_el.get('xyz') if axis_el is not None else None, 3, (1, 0, 0), where)
        if kind != 'fixed':
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:
                raise RobotModelError(f'{where}: zero axis')
            axis = axis / norm
        mimic_el = element.find('mimic')
        mimic = None
        if mimic_el is not None:
            mimic = Mimic(
                mimic_el.get('joint', ''),
                float(mimic_el.get('multiplier', 1.0)),
                float(mimic_el.get('offset', 0.0)),
            )
        return Joint(
            name,
            kind,
            parent.get('link', ''),
            child.get('link', ''),
            homogeneous(rpy_matrix(*rpy), xyz),
            axis,
            mimic,
        )

    @property
    def movable_joints(self) -> list[str]:
        """Names of the joints with a position (file order), mimic joints included."""
        return [j.name for j in self.joints.values() if j.type in MOVABLE_TYPES]

    def fixed_transforms(self) -> list[tuple[str, str, np.ndarray]]:
        """(parent link, child link, T_parent_child) of every fixed joint: /tf_static."""
        return [
            (j.parent, j.child, j.transform()) for j in self.joints.values() if j.type == 'fixed'
        ]

    def resolve_positions(self, positions: Mapping[str, float]) -> dict[str, float]:
        """Movable joint positions from `positions` plus the mimic joints of the named masters.

        As robot_state_publisher: a mimic joint the input names itself keeps that value; names
        that are not movable joints of this model are left out.
        """
        out = {
            name: float(q)
            for name, q in positions.items()
            if name in self.joints and self.joints[name].type in MOVABLE_TYPES
        }
        for joint in self.joints.values():
            if joint.mimic and joint.name not in out and joint.mimic.joint in positions:
                out[joint.name] = (
                    joint.mimic.multiplier * float(positions[joint.mimic.joint])
                    + joint.mimic.offset
                )
        return out

    def moving_transforms(
        self, positions: Mapping[str, float]
    ) -> list[tuple[str, str, np.ndarray]]:
        """Return (parent, child, T_parent_child) of each joint that moves with `positions`: /tf.

        The joints: each movable joint named in `positions` (rad or m) or mimicking one named there.
        Joints without a position are left out.
        """
        resolved = self.resolve_positions(positions)
        return [
            (j.parent, j.child, j.transform(resolved[j.name]))
            for j in self.joints.values()
            if j.name in resolved
        ]

    def link_poses(self, positions: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Return T_root_link (4x4, m) of every link reachable with the given positions.

        A movable joint without one cuts its subtree off. The chain composition a TF listener does.
        """
        resolved = self.resolve_positions(positions)
        children: dict[str, list[Joint]] = {}
        for joint in self.joints.values():
            children.setdefault(joint.parent, []).append(joint)
        poses = {self.root: np.eye(4)}
        stack = [self.root]
        while stack:
            link = stack.pop()
            for joint in children.get(link, []):
                if joint.type in MOVABLE_TYPES and joint.name not in resolved:
                    continue
                poses[joint.child] = poses[link] @ joint.transform(resolved.get(joint.name, 0.0))
                stack.append(joint.child)
        return poses


def joint_positions(
    names: Sequence[str], positions: Sequence[float], model_joints: Sequence[str]
) -> dict[str, float]:
    """{name: position} of a sensor_msgs/JointState's name and position arrays (rad or m).

    Raises JointStateError when name and position lengths differ, a name is given twice, or a
    joint of `model_joints` has a non-finite position. Names outside `model_joints` are
    ignored whatever their value (xarm_api reports other joints too); velocity and effort are
    not used.
    """
    if len(names) != len(positions):
        raise JointStateError(
            'lengths',
            f'name has {len(names)} entries but position has {len(positions)}: message ignored',
        )
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if list(names).count(n) > 1})
        raise JointStateError('duplicate', f'joints named more than once: {twice}: message ignored')
    known = set(model_joints)
    out = {n: float(q) for n, q in zip(names, positions) if n in known}
    bad = [n for n, q in out.items() if not math.isfinite(q)]
    if bad:
        raise JointStateError('non_finite', f'non-finite position of {bad}: message ignored')
    return out


def optical_from_frame() -> np.ndarray:
    """T_colorframe_opticalframe (4x4): realsense2_camera's ROS-to-optical rotation."""
    return homogeneous(quaternion_matrix(OPTICAL_QUATERNION_XYZW))


def camera_frame_names(camera_name: str = 'camera') -> tuple[str, str, str]:
    """Return realsense2_camera's frame names for camera `<n>`.

    (`<n>_link`, `<n>_color_frame`, `<n>_color_optical_frame`).
    """
    return f'{camera_name}_link', f'{camera_name}_color_frame', f'{camera_name}_color_optical_frame'


def camera_transforms(
    T_base_optical: np.ndarray,
    base_frame: str = 'link_base',
    camera_name: str = 'camera',
    T_link_color: np.ndarray | None = None,
    optical_frames: bool = True,
) -> list[tuple[str, str, np.ndarray]]:
    """Return the camera's /tf_static edges from the calibration (T_base_optical, 4x4, m).

    base_frame -> `<camera>_link` is chosen so that the chain ends at the calibrated colour
    optical frame: T_base_link = T_base_optical @ inv(T_link_color @ T_color_optical).
    T_link_color: the colour sensor in `<camera>_link` (realsense2_camera publishes it from the
    factory extrinsics; identity for the sim's single colour-aligned camera). With
    `optical_frames` the two edges below camera_link are returned too (the sim; on the robot
    realsense2_camera publishes them itself, so pass False there).
    """
    T_link_color = np.eye(4) if T_link_color is None else np.asarray(T_link_color, float)
    link, color, optical = camera_frame_names(camera_name)
    T_color_optical = optical_from_frame()
    T_base_link = np.asarray(T_base_optical, float) @ np.linalg.inv(T_link_color @ T_color_optical)
    edges = [(base_frame, link, T_base_link)]
    if optical_frames:
        edges += [(link, color, T_link_color), (color, optical, T_color_optical)]
    return edges


_MESH_PATH = re.compile(r'(<mesh\s+filename=")(?!package://|file://)([^"]+)(")')


def ros_urdf_text(render_urdf: str, package: str = PACKAGE) -> str:
    """Make the ROS URDF from the render URDF's text (see the module docstring).

    Relative mesh paths `meshes/X` become `package://<package>/meshes/X`; link_tcp and its fixed
    joint `joint_tcp` are added after xarm_gripper_base_link's last joint. Raises
    RobotModelError if the input has no xarm_gripper_base_link or already has link_tcp.
    """
    if f'name="{TCP_PARENT_LINK}"' not in render_urdf:
        raise RobotModelError(f'the render URDF has no link {TCP_PARENT_LINK}')
    if f'name="{TCP_LINK}"' in render_urdf:
        raise RobotModelError(f'the render URDF already has {TCP_LINK}')
    text = _MESH_PATH.sub(lambda m: f'{m[1]}package://{package}/{m[2]}{m[3]}', render_urdf)
    header = (
        '<!-- Generated by ros2_ws/src/xarm_sim_bridge/tools/make_ros_urdf.py from '
        "xarm_sim_bridge/robot/xarm6_with_gripper.urdf (the sim's render model): mesh "
        'paths as package:// URIs for RViz, plus link_tcp. Do not edit; regenerate. -->\n'
    )
    tcp = (
        f"  <!-- link_tcp = {TCP_PARENT_LINK} + {TCP_OFFSET[2]} m along z (xarm_ros2's "
        f'xarm_gripper macro) -->\n'
        f'  <joint name="joint_tcp" type="fixed">\n'
        f'    <origin rpy="0 0 0" xyz="{TCP_OFFSET[0]:g} {TCP_OFFSET[1]:g} {TCP_OFFSET[2]:g}"/>\n'
        f'    <parent link="{TCP_PARENT_LINK}"/>\n'
        f'    <child link="{TCP_LINK}"/>\n'
        f'  </joint>\n'
        f'  <link name="{TCP_LINK}"/>\n'
    )
    end = text.rindex('</robot>')
    text = text[:end] + tcp + text[end:]
    first_line_end = text.index('?>') + 2 if text.startswith('<?xml') else 0
    return text[:first_line_end] + '\n' + header + text[first_line_end:].lstrip('\n')


def mesh_uris(urdf_text: str) -> list[str]:
    """Every <mesh filename=...> of a URDF, in file order."""
    return re.findall(r'<mesh\s+filename="([^"]+)"', urdf_text)
