"""Forward and inverse kinematics of the xArm's link_tcp with Pinocchio (no ROS).

Frames: every pose is link_tcp expressed in link_base, as a 4x4 homogeneous matrix in metres.
Joint vectors are radians, ordered as `ArmKinematics.joint_names`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from gnfactor_common.contract import XARM6_JOINTS

# link_tcp = xarm_gripper_base_link translated +0.172 m along its z (as in xarm_ros2).
XARM_GRIPPER_TCP_OFFSET = (0.0, 0.0, 0.172)


def default_urdf_path() -> Path:
    """Return the xArm6 with gripper URDF that pybullet ships (the sim's robot)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / 'xarm' / 'xarm6_with_gripper.urdf'


@dataclass
class IkResult:
    """An IK answer: joints (rad), whether both tolerances hold, and the residual errors."""

    q: np.ndarray
    success: bool
    position_error: float  # metres
    rotation_error: float  # radians
    iterations: int


class ArmKinematics:
    """The arm joints of a URDF (all other joints locked at zero) plus an operational TCP frame."""

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        arm_joints: Sequence[str] = XARM6_JOINTS,
        tcp_parent_link: str = 'xarm_gripper_base_link',
        tcp_offset: Sequence[float] = XARM_GRIPPER_TCP_OFFSET,
        base_link: str = 'link_base',
    ) -> None:
        urdf_path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not urdf_path.is_file():
            raise FileNotFoundError(f'URDF not found: {urdf_path}')
        full = pin.buildModelFromUrdf(str(urdf_path))
        missing = [j for j in arm_joints if not full.existJointName(j)]
        if missing:
            raise ValueError(f'{urdf_path.name} has no joints {missing}')
        lock = [
            full.getJointId(full.names[i])
            for i in range(1, full.njoints)
            if full.names[i] not in arm_joints
        ]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        # Pinocchio orders joints by tree depth; keep the caller's order for every vector we expose.
        order = [self.model.getJointId(j) for j in arm_joints]
        if order != sorted(order):
            raise ValueError('arm_joints must be listed from the base outwards')
        self.joint_names = tuple(arm_joints)
        for link in (tcp_parent_link, base_link):
            if not self.model.existFrame(link):
                raise ValueError(f'{urdf_path.name} has no link {link!r}')
        parent = self.model.frames[self.model.getFrameId(tcp_parent_link)]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(tcp_offset, float))
        self.tcp_frame = self.model.addFrame(
            pin.Frame(
                'link_tcp',
                parent.parentJoint,
                self.model.getFrameId(tcp_parent_link),
                placement,
                pin.FrameType.OP_FRAME,
            )
        )
        self.base_frame = self.model.getFrameId(base_link)
        self.data = self.model.createData()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.urdf_velocity_limit = self.model.velocityLimit.copy()
        self._rng = np.random.default_rng(0)

    @property
    def dof(self) -> int:
        """Number of arm joints."""
        return self.model.nq

    def fk(self, q: Sequence[float]) -> np.ndarray:
        """link_tcp in link_base (4x4, metres) for joints q (rad)."""
        return self._tcp_in_base(np.asarray(q, float)).homogeneous

    def _tcp_in_base(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.base_frame].actInv(self.data.oMf[self.tcp_frame])

    max_step = 0.5  # rad, largest joint-space step of one CLIK iteration

    def solve(
        self,
        target: np.ndarray,
        q_current: Sequence[float],
        *,
        restarts: int = 12,
        position_tolerance: float = 1e-4,
        rotation_tolerance: float = 1e-3,
        max_iterations: int = 60,
    ) -> IkResult:
        """IK for link_tcp at `target` (4x4 in link_base, metres).

        Warm-starts from q_current; if that fails, tries `restarts` random seeds within the limits.
        Among successful answers returns the one nearest q_current (each joint with a range over
        2 pi is first moved by whole turns as close to q_current as its limits allow). Without a
        success, returns the best residual with success False.
        """
        q_current = np.clip(np.asarray(q_current, float), self.lower, self.upper)
        oMdes = pin.SE3(np.asarray(target, float))
        args = (oMdes, position_tolerance, rotation_tolerance, max_iterations)
        best = self._clik(q_current, *args)
        if best.success:
            best.q = self._nearest_equivalent(best.q, q_current)
            return best
        solutions: list[IkResult] = []
        seeds = self._structured_seeds(q_current, oMdes.translation)
        seeds += [self._rng.uniform(self.lower, self.upper) for _ in range(restarts)]
        for seed in seeds:
            result = self._clik(seed, *args)
            if result.success:
                result.q = self._nearest_equivalent(result.q, q_current)
                solutions.append(result)
                if len(solutions) >= 3:  # enough to choose from; bounds the latency
                    break
            elif (
                result.position_error + 0.1 * result.rotation_error
                < best.position_error + 0.1 * best.rotation_error
            ):
                best = result
        if solutions:
            return min(solutions, key=lambda r: float(np.sum((r.q - q_current) ** 2)))
        return best

    def _clik(
        self, q0: np.ndarray, oMdes: pin.SE3, pos_tol: float, rot_tol: float, max_iterations: int
    ) -> IkResult:
        # Damped least squares on log6 of the error, with the Jlog6 correction (Pinocchio CLIK).
        q = q0.copy()
        history: list[float] = []
        model, data = self.model, self.data
        for it in range(max_iterations):
            # One kinematics pass gives both the frame placements and the joint Jacobians.
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            current = data.oMf[self.base_frame].actInv(data.oMf[self.tcp_frame])
            iMd = current.actInv(oMdes)
            err = pin.log6(iMd).vector
            pos_err = float(np.linalg.norm(current.translation - oMdes.translation))
            rot_err = float(np.linalg.norm(err[3:]))
            if pos_err < pos_tol and rot_err < rot_tol:
                return IkResult(q, True, pos_err, rot_err, it)
            # Stuck (a joint limit or a local minimum): give up early so a restart gets the time.
            history.append(pos_err + 0.1 * rot_err)
            if len(history) > 8 and history[-1] > 0.98 * history[-9]:
                return IkResult(q, False, pos_err, rot_err, it)
            # Base frame is fixed in the world, so the LOCAL Jacobian of the TCP is the one we need.
            J = pin.getFrameJacobian(model, data, self.tcp_frame, pin.LOCAL)
            J = -pin.Jlog6(iMd.inverse()) @ J
            v = -J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
            # Clamping the step keeps far-from-seed solves from oscillating (measured: 99% vs 87%).
            norm = float(np.linalg.norm(v))
            if norm > self.max_step:
                v *= self.max_step / norm
            q = np.clip(pin.integrate(self.model, q, v), self.lower, self.upper)
        current = self._tcp_in_base(q)
        err = pin.log6(current.actInv(oMdes)).vector
        pos_err = float(np.linalg.norm(current.translation - oMdes.translation))
        rot_err = float(np.linalg.norm(err[3:]))
        return IkResult(
            q, pos_err < pos_tol and rot_err < rot_tol, pos_err, rot_err, max_iterations
        )

    def _structured_seeds(self, q: np.ndarray, target_position: np.ndarray) -> list[np.ndarray]:
        # Cheap guesses that fix the usual warm-start failures before random restarts: joints
        # near a +-2 pi limit recentred, the arm turned towards the target, the wrist flipped.
        wide = (self.upper - self.lower) > 2 * np.pi + 1e-6
        centred = np.where(wide, q - 2 * np.pi * np.round(q / (2 * np.pi)), q)
        facing = centred.copy()
        facing[0] = np.arctan2(target_position[1], target_position[0])
        seeds = [centred, facing]
        if self.dof == 6:
            for base in (centred, facing):
                flipped = base.copy()
                flipped[3], flipped[4], flipped[5] = base[3] + np.pi, -base[4], base[5] + np.pi
                seeds.append(
                    np.where(wide, flipped - 2 * np.pi * np.round(flipped / (2 * np.pi)), flipped)
                )
        return [np.clip(s, self.lower, self.upper) for s in seeds]

    def _nearest_equivalent(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        turns = np.round((reference - q) / (2 * np.pi))
        shifted = q + turns * 2 * np.pi
        ok = (shifted >= self.lower) & (shifted <= self.upper)
        return np.where(ok, shifted, q)

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Return a uniformly random joint vector within the limits (rad)."""
        return rng.uniform(self.lower, self.upper)
