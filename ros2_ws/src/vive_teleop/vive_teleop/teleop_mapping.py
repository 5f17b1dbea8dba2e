"""Controller motion -> TCP target: clutch, frame mapping, bounds and bad-input guards (no ROS).

Frames: the VR standing frame (OpenVR TrackingUniverseStanding: y up, metres) and link_base.
`R_base_vr` (3x3) rotates VR vectors into link_base; it comes from the calibration file.

Motion is relative. When the clutch (grip) is pressed, both origins are anchored: the
controller pose C0 (VR) and the robot TCP pose T0 (link_base). While held, the target is

    position = p_T0 + scale * R_base_vr @ (p_C - p_C0)
    rotation = (R_base_vr @ R_C @ R_C0^T @ R_base_vr^T) @ R_T0

i.e. the controller's displacement since the grab, expressed in the robot base, applied to the
robot's pose at the grab. Releasing and re-grabbing re-anchors both. Rotations are composed as
matrices, never by adding Euler angles. No clutch: no target (a dead-man switch).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from gnfactor_common.geometry import pose_matrix


@dataclass
class ControllerSample:
    """One controller reading: VR standing-frame pose (4x4, m), validity and buttons."""

    time: float  # s
    pose: np.ndarray  # 4x4, controller in the VR standing frame
    valid: bool = True  # the tracker's pose-valid flag
    connected: bool = True
    grip: bool = False  # clutch / dead-man
    trigger: float = 0.0  # 0..1, gripper closing
    keyframe_button: bool = False  # menu button: mark a keyframe
    episode_button: bool = False  # trackpad press: start / stop an episode


@dataclass
class TeleopConfig:
    """Mapping settings: scale, workspace box (m, link_base), jump guard (m per sample)."""

    R_base_vr: np.ndarray = field(default_factory=lambda: np.eye(3))
    scale: float = 1.0
    workspace_min: np.ndarray = field(default_factory=lambda: np.array([0.05, -0.6, 0.0]))
    workspace_max: np.ndarray = field(default_factory=lambda: np.array([0.9, 0.6, 0.8]))
    max_jump: float = 0.05  # a larger controller step between two samples is a glitch
    trigger_closed_above: float = 0.5


@dataclass
class TeleopOutput:
    """What one sample produced: a TCP target (or None: hold) and events to act on."""

    target: Optional[np.ndarray] = None  # 4x4 link_tcp in link_base
    gripper_closed: Optional[bool] = None
    mark_keyframe: bool = False
    toggle_episode: bool = False
    at_bound: bool = False  # target was clipped to the workspace box
    warning: Optional[str] = None


def _is_rigid(T: np.ndarray) -> bool:
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(np.allclose(R.T @ R, np.eye(3), atol=1e-3) and np.linalg.det(R) > 0)


class TeleopMapper:
    """Stateful mapping from controller samples to TCP targets; see the module docstring."""

    def __init__(self, config: TeleopConfig) -> None:
        self.config = config
        self._anchor: Optional[tuple[np.ndarray, np.ndarray]] = None  # (C0, T0)
        self._last_pose: Optional[np.ndarray] = None
        self._last_target: Optional[np.ndarray] = None
        self._buttons = {'keyframe': False, 'episode': False}
        self._gripper_closed: Optional[bool] = None

    @property
    def engaged(self) -> bool:
        """True while the clutch holds an anchor."""
        return self._anchor is not None

    def hold(self) -> None:
        """Drop the anchor (a refused input): the next good sample re-anchors, nothing jumps."""
        self._anchor = None
        self._last_pose = None

    def update(self, sample: ControllerSample, robot_tcp: np.ndarray) -> TeleopOutput:
        """Process one sample; `robot_tcp` is the current link_tcp in link_base (4x4)."""
        out = TeleopOutput()
        out.mark_keyframe = self._edge('keyframe', sample.keyframe_button)
        out.toggle_episode = self._edge('episode', sample.episode_button)
        closed = sample.trigger > self.config.trigger_closed_above
        if closed != self._gripper_closed:
            self._gripper_closed = closed
            out.gripper_closed = closed
        problem = self._bad_input(sample)
        if problem:
            # Hold: drop the anchor so the next good sample re-anchors instead of jumping.
            self._anchor = None
            self._last_pose = None
            out.warning = problem
            return out
        if not sample.grip:
            self._anchor = None
            self._last_pose = sample.pose
            return out
        if self._anchor is None:
            self._anchor = (sample.pose.copy(), np.asarray(robot_tcp, float).copy())
        self._last_pose = sample.pose
        out.target, out.at_bound = self._map(sample.pose)
        self._last_target = out.target
        return out

    def _edge(self, name: str, pressed: bool) -> bool:
        rising = pressed and not self._buttons[name]
        self._buttons[name] = pressed
        return rising

    def _bad_input(self, sample: ControllerSample) -> Optional[str]:
        if not sample.connected:
            return 'controller disconnected'
        if not sample.valid:
            return 'tracking lost (pose not valid)'
        if not _is_rigid(np.asarray(sample.pose, float)):
            return 'controller pose is not a finite rigid transform'
        if self._last_pose is not None:
            step = float(np.linalg.norm(sample.pose[:3, 3] - self._last_pose[:3, 3]))
            if step > self.config.max_jump:
                return f'controller jumped {step * 100:.1f} cm in one sample'
        return None

    def _map(self, pose: np.ndarray) -> tuple[np.ndarray, bool]:
        C0, T0 = self._anchor
        R = self.config.R_base_vr
        delta_p = R @ (pose[:3, 3] - C0[:3, 3]) * self.config.scale
        delta_R = R @ pose[:3, :3] @ C0[:3, :3].T @ R.T
        target = np.eye(4)
        target[:3, :3] = delta_R @ T0[:3, :3]
        position = T0[:3, 3] + delta_p
        clipped = np.clip(position, self.config.workspace_min, self.config.workspace_max)
        target[:3, 3] = clipped
        return target, bool(np.any(clipped != position))


# Joy messages: at most this many buttons / axes (the controller sends 5 and 1).
MAX_JOY_ENTRIES = 64
# A controller quaternion whose norm is outside 1 +- this is refused (within it: normalised).
QUATERNION_NORM_TOLERANCE = 0.1


def controller_pose(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """Return the 4x4 controller pose of a /vive/controller/pose message's position and orientation.

    Raises ValueError saying what is wrong: a NaN or infinite value, or a quaternion whose norm
    is not within 1 +- QUATERNION_NORM_TOLERANCE (a zero quaternion included; one within the
    tolerance is normalised).
    """
    p = np.asarray(position, dtype=float)
    q = np.asarray(quaternion_xyzw, dtype=float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError(
            f'pose has a NaN or infinite value: position {p.tolist()}, orientation {q.tolist()}'
        )
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(
            f'orientation quaternion has norm {norm:.3g}, not within '
            f'1 +- {QUATERNION_NORM_TOLERANCE:g}'
        )
    return pose_matrix(p, q / norm)


def check_joy(axes: Sequence[float], buttons: Sequence[int], n_buttons: int = 5) -> None:
    """Check a /vive/controller/joy message: axes [trigger 0..1], buttons of 0/1.

    Raises ValueError saying what is wrong: no axes, fewer than `n_buttons` buttons, more than
    MAX_JOY_ENTRIES of either, a NaN or infinite axis, a trigger outside 0..1, or a button
    that is not 0 or 1.
    """
    if not len(axes):
        raise ValueError('axes is empty (expected [trigger])')
    if len(buttons) < n_buttons:
        raise ValueError(
            f'{len(buttons)} buttons, expected {n_buttons} '
            f'[grip, keyframe, episode, pose_valid, connected]'
        )
    if len(axes) > MAX_JOY_ENTRIES or len(buttons) > MAX_JOY_ENTRIES:
        raise ValueError(
            f'{len(axes)} axes and {len(buttons)} buttons: more than {MAX_JOY_ENTRIES}'
        )
    a = np.asarray(axes, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f'axes hold a NaN or infinite value: {a.tolist()[:8]}')
    if not 0.0 <= a[0] <= 1.0:
        raise ValueError(f'trigger axis {a[0]:.3g} is outside 0..1')
    bad = [int(b) for b in buttons if int(b) not in (0, 1)]
    if bad:
        raise ValueError(f'buttons must be 0 or 1, got {bad[:8]}')


def arm_joint_positions(
    names: Sequence[str], positions: Sequence[float], wanted: Sequence[str]
) -> dict[str, float]:
    """Return the `wanted` joints' positions (rad) of a /joint_states message.

    Others are ignored, so a flood of unknown names holds no memory.

    Raises ValueError saying what is wrong: name and position of different lengths, a wanted
    joint named twice, or a NaN or infinite position of a wanted joint.
    """
    if len(names) != len(positions):
        raise ValueError(f'name has {len(names)} entries but position has {len(positions)}')
    wanted_set = set(wanted)
    out: dict[str, float] = {}
    for name, value in zip(names, positions):
        if name not in wanted_set:
            continue
        if name in out:
            raise ValueError(f'{name} is named twice')
        value = float(value)
        if not np.isfinite(value):
            raise ValueError(f'{name} position is {value}')
        out[name] = value
    return out


class ButtonLatch:
    """Joy buttons between two pose samples: a press in any message in between counts.

    The controller's buttons and pose come on two topics; on a loaded machine several Joy
    messages can arrive between two handled poses, and a short press must still give an edge.
    """

    def __init__(self, presses: Sequence[int]) -> None:
        self.presses = tuple(presses)  # indices of edge-triggered buttons; the rest are states
        self._held: dict[int, bool] = {}
        self._newest: list[int] = []

    def add(self, buttons: Sequence[int]) -> None:
        """One Joy message's buttons (0/1)."""
        self._newest = [int(b) for b in buttons]
        for i in self.presses:
            if i < len(self._newest):
                self._held[i] = self._held.get(i, False) or bool(self._newest[i])

    def take(self) -> list[int]:
        """Return the buttons for the next pose sample.

        The newest message's, with each press button 1 if it was down in any message since the last
        take.
        """
        out = list(self._newest)
        for i, down in self._held.items():
            if i < len(out):
                out[i] = int(down or out[i])
        self._held = {}
        return out


def calibrate_rotation(x_motion_vr: np.ndarray, y_motion_vr: np.ndarray) -> np.ndarray:
    """R_base_vr from two controller motions: one along the robot's +x, then one along +y.

    Each argument is the controller's displacement (VR frame, m) during that motion. The
    second is orthogonalised against the first; z completes a right-handed frame.
    """
    x = np.asarray(x_motion_vr, float)
    y = np.asarray(y_motion_vr, float)
    if np.linalg.norm(x) < 0.05 or np.linalg.norm(y) < 0.05:
        raise ValueError('move the controller at least 5 cm along each robot axis')
    x = x / np.linalg.norm(x)
    y = y - np.dot(y, x) * x
    if np.linalg.norm(y) < 0.02:
        raise ValueError('the two motions are nearly parallel: move along x, then along y')
    y = y / np.linalg.norm(y)
    z = np.cross(x, y)
    R_vr_base = np.column_stack([x, y, z])  # robot axes expressed in VR
    return R_vr_base.T


def load_vr_calibration(path: str | Path) -> np.ndarray:
    """R_base_vr (3x3) from a calibration YAML (`rotation_xyzw`, link_base <- vive_standing)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
        q = np.asarray(data['rotation_xyzw'], float)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'VR calibration {path}: {exc}') from exc
    if q.shape != (4,) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise ValueError(f'VR calibration {path}: rotation_xyzw must be a unit quaternion')
    return Rotation.from_quat(q).as_matrix()


def save_vr_calibration(path: str | Path, R_base_vr: np.ndarray) -> None:
    """Write R_base_vr as the calibration YAML that `teleop` reads."""
    q = Rotation.from_matrix(R_base_vr).as_quat().tolist()
    Path(path).write_text(
        yaml.safe_dump(
            {'parent_frame': 'link_base', 'child_frame': 'vive_standing', 'rotation_xyzw': q},
            sort_keys=False,
        )
    )
