"""Keyframe checks, pose/gripper pairing and keyframe -> joint trajectory planning (no ROS).

A keyframe is a link_tcp target pose in link_base (metres, quaternion xyzw) plus two flags:
gripper_open and ignore_collisions. See docs/interfaces.md, "Keyframe execution rules".
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Generic, Hashable, Sequence, TypeVar

import numpy as np

from gnfactor_common.contract import GRIPPER_CLOSED, GRIPPER_OPEN
from gnfactor_common.geometry import pose_matrix

from .kinematics import ArmKinematics
from .trajectory_planning import JointMotionPlanner, SampledTrajectory


class KeyframeRejected(ValueError):
    """A keyframe that must not be executed; the message says why."""


@dataclass
class Keyframe:
    """A validated keyframe: position (m) and unit quaternion xyzw of link_tcp in link_base."""

    position: np.ndarray
    quaternion: np.ndarray
    gripper_open: bool
    ignore_collisions: bool

    def matrix(self) -> np.ndarray:
        """Return the target as a 4x4 homogeneous transform link_base <- link_tcp."""
        return pose_matrix(self.position, self.quaternion)


@dataclass
class Workspace:
    """Axis-aligned box in link_base (metres) that every TCP target must lie in."""

    minimum: np.ndarray
    maximum: np.ndarray

    def contains(self, p: np.ndarray) -> bool:
        """Return True if point p (m, link_base) lies inside the box, bounds included."""
        return bool(np.all(p >= self.minimum) and np.all(p <= self.maximum))


def validate_pose(
    frame_id: str, position: Sequence[float], quaternion: Sequence[float], workspace: Workspace
) -> tuple[np.ndarray, np.ndarray]:
    """Check a link_tcp target; return (position m, unit quaternion xyzw) or raise saying why.

    Quaternions with a norm in [0.9, 1.1] are normalised; a (near-)zero one or one far from
    unit length is refused rather than guessed at.
    """
    if frame_id != 'link_base':
        raise KeyframeRejected(f"pose frame_id is {frame_id!r}, expected 'link_base'")
    p = np.asarray(position, float)
    q = np.asarray(quaternion, float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise KeyframeRejected(f'pose has non-finite values: position {p}, orientation {q}')
    norm = float(np.linalg.norm(q))
    if norm < 1e-6:
        raise KeyframeRejected('pose orientation is a zero quaternion')
    if abs(norm - 1.0) > 0.1:
        raise KeyframeRejected(f'pose orientation quaternion has norm {norm:.3f}, not a rotation')
    if not workspace.contains(p):
        raise KeyframeRejected(
            f'position {np.round(p, 4).tolist()} m is outside the workspace '
            f'{workspace.minimum.tolist()} .. {workspace.maximum.tolist()}'
        )
    return p, q / norm


def make_keyframe(
    frame_id: str,
    position: Sequence[float],
    quaternion: Sequence[float],
    gripper_names: Sequence[str],
    gripper_values: Sequence[float],
    workspace: Workspace,
) -> Keyframe:
    """Validate a keyframe's raw fields (see validate_pose) and return it, or raise saying why."""
    p, q = validate_pose(frame_id, position, quaternion, workspace)
    flags = dict(zip(gripper_names, gripper_values))
    for name in ('gripper_open', 'ignore_collisions'):
        value = flags.get(name)
        if value is None or not np.isfinite(value) or value not in (0.0, 1.0):
            raise KeyframeRejected(f'gripper message needs {name} = 0.0 or 1.0, got {value}')
    return Keyframe(p, q, bool(flags['gripper_open']), bool(flags['ignore_collisions']))


@dataclass
class ArmPlan:
    """The arm part of an executable keyframe, and the gripper position to apply after it."""

    trajectory: SampledTrajectory
    goal: np.ndarray  # rad, final arm joints
    gripper_position: float  # drive_joint rad after arrival
    waypoints: list = field(default_factory=list)  # joint waypoints the motion rests at


class KeyframePlanner:
    """IK + Ruckig: turns a Keyframe and the current joints into a joint trajectory."""

    def __init__(
        self,
        kinematics: ArmKinematics,
        planner: JointMotionPlanner,
        *,
        approach_distance: float = 0.10,
        approach_steps: int = 3,
        position_tolerance: float = 1e-3,
        rotation_tolerance: float = 0.01,
        dt: float = 0.01,
    ) -> None:
        self.kinematics = kinematics
        self.planner = planner
        self.approach_distance = approach_distance
        self.approach_steps = max(1, approach_steps)
        self.position_tolerance = position_tolerance
        self.rotation_tolerance = rotation_tolerance
        self.dt = dt

    def _ik(self, target: np.ndarray, q_seed: np.ndarray, what: str) -> np.ndarray:
        result = self.kinematics.solve(
            target,
            q_seed,
            position_tolerance=self.position_tolerance,
            rotation_tolerance=self.rotation_tolerance,
        )
        if not result.success:
            raise KeyframeRejected(
                f'{what} is unreachable: IK residual {result.position_error * 1000:.1f} mm, '
                f'{np.degrees(result.rotation_error):.2f} deg'
            )
        return result.q

    def plan(self, keyframe: Keyframe, q_current: Sequence[float]) -> ArmPlan:
        """Plan the arm motion for `keyframe` from joints q_current (rad).

        ignore_collisions: one joint-space motion to the target. Otherwise: to a pre-pose
        `approach_distance` back along the target's tool z, then straight in along tool z in
        `approach_steps` IK-solved steps, each a rest-to-rest segment.
        """
        q_current = np.asarray(q_current, float)
        target = keyframe.matrix()
        waypoints = [q_current]
        if not keyframe.ignore_collisions and self.approach_distance > 0:
            for step in range(self.approach_steps, 0, -1):
                backed = target.copy()
                offset = self.approach_distance * step / self.approach_steps
                backed[:3, 3] = target[:3, 3] - offset * target[:3, 2]
                waypoints.append(self._ik(backed, waypoints[-1], f'pre-pose {offset:.3f} m back'))
        waypoints.append(self._ik(target, waypoints[-1], 'target pose'))
        trajectory = self.planner.plan(waypoints, dt=self.dt)
        lower, upper = self.kinematics.lower, self.kinematics.upper
        outside = (trajectory.positions < lower - 1e-9) | (trajectory.positions > upper + 1e-9)
        if np.any(outside):  # the controller would refuse it (the xArm faults on such a command)
            j = int(np.flatnonzero(outside.any(axis=0))[0])
            raise KeyframeRejected(
                f'planned motion leaves the limits of {self.kinematics.joint_names[j]}'
            )
        gripper = GRIPPER_OPEN if keyframe.gripper_open else GRIPPER_CLOSED
        return ArmPlan(trajectory, waypoints[-1], gripper, waypoints)


def tcp_path(
    kinematics: ArmKinematics, trajectory: SampledTrajectory, stride: int = 1
) -> np.ndarray:
    """link_tcp positions (m, link_base) along a planned joint trajectory, [N, 3]."""
    return np.array(
        [kinematics.fk(q)[:3, 3] for q in trajectory.positions[:: max(1, stride)]]
        + [kinematics.fk(trajectory.positions[-1])[:3, 3]]
    )


def check_tcp_path(path: np.ndarray, workspace: Workspace, min_height: float) -> None:
    """Raise KeyframeRejected if the TCP would leave the workspace box or go below the table.

    The table plane is z = `min_height` (m, link_base); checked anywhere along `path` ([N, 3] m),
    not only at the target: a joint-space motion between two good poses can sweep through the
    table.
    """
    low = np.flatnonzero(path[:, 2] < min_height)
    if low.size:
        z = float(path[low[0], 2])
        raise KeyframeRejected(
            f'the motion takes the TCP to z = {z:.3f} m, below the table '
            f'plane {min_height:.3f} m ({100 * low[0] / len(path):.0f} % of '
            'the way)'
        )
    outside = np.flatnonzero(
        np.any(path < workspace.minimum - 1e-9, axis=1)
        | np.any(path > workspace.maximum + 1e-9, axis=1)
    )
    if outside.size:
        where = np.round(path[outside[0]], 3).tolist()
        raise KeyframeRejected(
            f'the motion takes the TCP to {where} m, outside the workspace '
            f'{workspace.minimum.tolist()} .. {workspace.maximum.tolist()}'
        )


# How far (rad) a gripper result may end from its target and count as reached: xarm_api's own
# "reached" window, 15 pulses (xarm_driver.cpp).
GRIPPER_REACHED_TOLERANCE = 0.015
# How much further (rad) from its target than at the start a gripper result may end and still be
# judged as the gripper's own move: fingers closing on an object can spring back a little.
GRIPPER_MOVED_AWAY_MARGIN = 0.05


def gripper_outcome(
    target: float,
    final_position: float,
    start_position: float | None = None,
    tolerance: float = GRIPPER_REACHED_TOLERANCE,
) -> tuple[bool, str]:
    """Judge a gripper action's result: (succeeded, what happened), drive_joint rad.

    xarm_api's GripperCommand result carries only the final position (it never sets stalled or
    reached_goal), so a grasp is a closing move that stopped short of its target: the fingers
    met an object. An opening move that stopped short did not open: a failure. start_position
    (the reading when the goal went out; None: unknown) rules out a "grasp" that ended further
    from the target than it began: something else moved the gripper (a sim episode reset, a
    command from another client), and that result must not be taken for a hold.
    """
    if abs(final_position - target) <= tolerance:
        return True, f'gripper reached {final_position:.3f} rad'
    if start_position is not None and (
        abs(final_position - target) > abs(start_position - target) + GRIPPER_MOVED_AWAY_MARGIN
    ):
        return False, (
            f'gripper moved away from its target: {start_position:.3f} -> '
            f'{final_position:.3f} rad while going to {target:.3f} (moved by something else?)'
        )
    if target > final_position:
        return True, (
            f'gripper holding an object: stopped at {final_position:.3f} rad closing '
            f'to {target:.3f}'
        )
    return False, f'gripper stuck at {final_position:.3f} rad opening to {target:.3f}'


K = TypeVar('K', bound=Hashable)


class StampPairer(Generic[K]):
    """Pairs the pose and gripper halves of keyframes by stamp; lone halves expire.

    Times are seconds on any monotonic clock the caller uses consistently.
    """

    def __init__(self, timeout: float, capacity: int = 64) -> None:
        self.timeout = timeout
        self.capacity = capacity  # lone halves kept per kind: a flood of unpaired halves is bounded
        self._poses: dict[K, tuple[float, object]] = {}
        self._grippers: dict[K, tuple[float, object]] = {}
        self._evicted: list[tuple[str, K]] = []

    def _store(self, kind: str, store: dict, stamp: K, item: object, now: float) -> None:
        store.pop(stamp, None)
        store[stamp] = (now, item)
        while len(store) > self.capacity:  # dicts keep insertion order: the oldest goes
            self._evicted.append((kind, next(iter(store))))
            del store[next(iter(store))]

    def add_pose(self, stamp: K, pose: object, now: float):
        """Store a pose; return (pose, gripper) if its gripper half is already here."""
        if stamp in self._grippers:
            return pose, self._grippers.pop(stamp)[1]
        self._store('pose', self._poses, stamp, pose, now)
        return None

    def add_gripper(self, stamp: K, gripper: object, now: float):
        """Store a gripper half; return (pose, gripper) if its pose is already here."""
        if stamp in self._poses:
            return self._poses.pop(stamp)[1], gripper
        self._store('gripper', self._grippers, stamp, gripper, now)
        return None

    def expire(self, now: float) -> list[tuple[str, K]]:
        """Drop halves older than the timeout (or beyond the capacity).

        Return [('pose' | 'gripper', stamp), ...].
        """
        dropped, self._evicted = self._evicted, []
        for kind, store in (('pose', self._poses), ('gripper', self._grippers)):
            for stamp in [s for s, (t, _) in store.items() if now - t > self.timeout]:
                del store[stamp]
                dropped.append((kind, stamp))
        return dropped


class StatusMemory(Generic[K]):
    """The latest status of the most recent keyframes, by stamp.

    A sender that heard no status may publish a keyframe again with the same stamp (DDS can lose
    a message sent before discovery has finished both ways). A stamp found here is not executed
    again: its stored status is sent back instead.
    """

    def __init__(self, capacity: int = 64) -> None:
        self.capacity = capacity
        self._status: OrderedDict[K, tuple[bytes, int]] = OrderedDict()

    def record(self, stamp: K, goal_id: bytes, status: int) -> None:
        """Remember `status` (action_msgs/GoalStatus code) as the keyframe's latest."""
        self._status[stamp] = (goal_id, status)
        self._status.move_to_end(stamp)
        while len(self._status) > self.capacity:
            self._status.popitem(last=False)

    def get(self, stamp: K) -> tuple[bytes, int] | None:
        """(goal_id, latest status) of a keyframe seen before; None for a new stamp."""
        return self._status.get(stamp)
