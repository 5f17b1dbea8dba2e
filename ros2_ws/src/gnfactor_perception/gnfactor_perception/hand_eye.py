"""Eye-to-hand calibration of a fixed camera against the arm with a ChArUco board (no ROS).

The board is held by the gripper (rigidly, at an unknown place); the camera stands still and
looks at it. For each arm pose i we know (frames as in docs/interfaces.md, metres, radians):

- B_i = T_base_tcp_i: link_tcp in link_base, from forward kinematics of the joint state;
- A_i = T_optical_board_i: the board in camera_color_optical_frame, from solvePnP on the
  detected ChArUco corners with the camera's K (and plumb_bob distortion).

Two transforms are constant and unknown: X = T_base_optical (what the voxelizer needs; the
calibration file's link_base <- camera_color_optical_frame) and Y = T_tcp_board (where the
board sits in the gripper). Every pose gives the loop

    T_base_optical @ A_i = B_i @ T_tcp_board          (both = T_base_board_i)

OpenCV convention used (cv2.calibrateRobotWorldHandEye, OpenCV 4.12, calib3d docs): it solves
A X = Z B with A = cTw (R_world2cam: world -> camera), B = gTb (R_base2gripper: base ->
gripper), and returns X = wTb (R_base2world) and Z = cTg (R_gripper2cam); i.e.
cTw @ wTb = cTg @ gTb. It is written for a camera on the gripper and a static target ("world").
Eye-to-hand is the same equation with the roles swapped: OpenCV's "camera" is our board (it
rides on the gripper), OpenCV's "world" is our camera (static), so

    R_world2cam, t_world2cam    <- inv(A_i) = T_board_optical   (point in optical -> board)
    R_base2gripper, t_base2gripper <- inv(B_i) = T_tcp_base     (point in link_base -> tcp)
    R_base2world, t_base2world  -> T_optical_base  = inv(T_base_optical)
    R_gripper2cam, t_gripper2cam -> T_board_tcp    = inv(T_tcp_board)

and indeed T_board_optical @ T_optical_base = T_board_tcp @ T_tcp_base (= T_board_base) is the
loop above inverted. The linear answer (Shah's method) is then refined by Levenberg-Marquardt
on the reprojection error of every detected corner through the loop,
u = project(K, d, inv(X) @ B_i @ Y @ p_board), which is what the pixel noise is measured in.

Board frame (OpenCV CharucoBoard, 4.7+): origin at the outer top-left corner of the image that
`generateImage` draws, x along the squares_x direction (right in the image), y along squares_y
(down in the image), z into the board (away from a viewer who sees the printed face).

Refusals raise CalibrationRefused (or BoardNotDetected for one image) with a message saying
what is wrong and what to do; nothing is written by the caller then.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


class CalibrationRefused(ValueError):
    """The calibration cannot be trusted; the message says why and what to change."""


class BoardNotDetected(ValueError):
    """No usable ChArUco board in one image (the message says how much was found)."""


@dataclass(frozen=True)
class CharucoBoardConfig:
    """Geometry of the printed ChArUco board (lengths in metres, as printed: measure them).

    squares_x, squares_y: chessboard squares along the board's x (image right) and y (image
    down); square_length: side of a chessboard square; marker_length: side of an ArUco marker
    (< square_length); dictionary: an OpenCV predefined dictionary name (cv2.aruco.DICT_*);
    legacy_pattern: boards printed by OpenCV < 4.6 with an even squares_y.
    """

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.035
    marker_length: float = 0.026
    dictionary: str = 'DICT_4X4_50'
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise ValueError(
                f'a ChArUco board needs at least 2x2 squares, got {self.squares_x}x{self.squares_y}'
            )
        if not 0.0 < self.marker_length < self.square_length:
            raise ValueError(
                f'marker_length must be in (0, square_length = '
                f'{self.square_length}), got {self.marker_length}'
            )
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f'unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)')

    def board(self) -> cv2.aruco.CharucoBoard:
        """Return the OpenCV board object."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_length, self.marker_length, d
        )
        b.setLegacyPattern(self.legacy_pattern)
        return b

    @property
    def size(self) -> tuple[float, float]:
        """(width along x, height along y) of the chessboard area, m."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def centre(self) -> np.ndarray:
        """Centre of the chessboard area in the board frame, m."""
        w, h = self.size
        return np.array([w / 2, h / 2, 0.0])

    def image(self, pixels_per_metre: float, margin: float = 0.0) -> np.ndarray:
        """Draw the board to print or texture: uint8 grey, `margin` m of white around the squares.

        The squares span exactly squares_x * square_length * pixels_per_metre pixels (rounded).
        """
        w, h = self.size
        margin_px = int(round(margin * pixels_per_metre))
        size = (
            int(round(w * pixels_per_metre)) + 2 * margin_px,
            int(round(h * pixels_per_metre)) + 2 * margin_px,
        )
        return self.board().generateImage(size, marginSize=margin_px, borderBits=1)


@dataclass
class BoardObservation:
    """The board seen in one image: corners (pixels), their board points and the PnP pose."""

    ids: np.ndarray  # (N,) ChArUco corner ids
    image_points: np.ndarray  # (N, 2) pixels (u right, v down; pixel centres at integers)
    object_points: np.ndarray  # (N, 3) the same corners in the board frame, m
    T_optical_board: np.ndarray  # 4x4, board in camera_color_optical_frame, m
    reprojection_rms: float  # px, of the PnP pose itself
    markers: int = 0  # ArUco markers found


@dataclass(frozen=True)
class HandEyeSettings:
    """Acceptance rules of a calibration (defaults are those of the `calibrate` node).

    min_poses: good samples (board detected) needed; min_corners: ChArUco corners for a usable
    image; min_rotation_spread_deg: the gripper orientations must differ by at least this
    (largest pairwise angle), and turn about two axes (their spread across the main turning
    axis at least half of it); min_translation_spread: largest pairwise TCP distance, m;
    max_residual_mm / max_residual_deg: per pose, the loop residual (measured board pose vs
    the one predicted by the calibration) at the board centre; max_reprojection_px: per pose,
    RMS reprojection of the corners through the calibrated loop.
    """

    min_poses: int = 8
    min_corners: int = 6
    min_rotation_spread_deg: float = 10.0
    min_translation_spread: float = 0.05
    max_residual_mm: float = 10.0
    max_residual_deg: float = 3.0
    max_reprojection_px: float = 2.0


@dataclass
class PoseResidual:
    """How well one sample fits the calibration."""

    index: int
    label: str
    translation_mm: float  # board centre, measured (PnP) vs predicted, in the camera frame
    rotation_deg: float  # board orientation, measured vs predicted
    reprojection_px: float  # RMS over the sample's corners through the calibrated loop
    corners: int

    def line(self) -> str:
        """One human-readable line."""
        return (
            f'{self.label + ":":<14s} loop {self.translation_mm:6.2f} mm '
            f'{self.rotation_deg:5.2f} deg  reprojection {self.reprojection_px:5.2f} px '
            f'({self.corners} corners)'
        )


@dataclass
class HandEyeResult:
    """The calibration: T_base_optical, T_tcp_board (4x4, m) and the per-pose residuals."""

    T_base_optical: np.ndarray
    T_tcp_board: np.ndarray
    residuals: list[PoseResidual]
    initial_T_base_optical: np.ndarray  # OpenCV's linear answer, before refinement
    images_without_board: int = 0

    @property
    def translation(self) -> list[float]:
        """Camera optical centre in link_base, m."""
        return self.T_base_optical[:3, 3].tolist()

    @property
    def rotation_xyzw(self) -> list[float]:
        """link_base <- optical frame rotation as a unit quaternion (x, y, z, w)."""
        return Rotation.from_matrix(self.T_base_optical[:3, :3]).as_quat().tolist()

    def report(self) -> str:
        """Residual table and summary, for the terminal."""
        lines = [r.line() for r in self.residuals]
        t = np.array([r.translation_mm for r in self.residuals])
        a = np.array([r.rotation_deg for r in self.residuals])
        px = np.array([r.reprojection_px for r in self.residuals])
        lines.append(
            f'{len(self.residuals)} poses: loop residual mean {t.mean():.2f} mm / '
            f'{a.mean():.2f} deg, max {t.max():.2f} mm / {a.max():.2f} deg; '
            f'reprojection RMS mean {px.mean():.2f} px, max {px.max():.2f} px'
        )
        if self.images_without_board:
            lines.append(f'{self.images_without_board} image(s) without the board were left out')
        x, y, z = self.translation
        qx, qy, qz, qw = self.rotation_xyzw
        lines.append(
            f'T_base_optical: translation [{x:.4f}, {y:.4f}, {z:.4f}] m, rotation_xyzw '
            f'[{qx:.5f}, {qy:.5f}, {qz:.5f}, {qw:.5f}]'
        )
        bx, by, bz = self.T_tcp_board[:3, 3]
        lines.append(f'T_tcp_board: translation [{bx:.4f}, {by:.4f}, {bz:.4f}] m')
        return '\n'.join(lines)


def _transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, float).reshape(3)
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return _transform(R.T, -R.T @ t)


def observe_corners(
    ids: np.ndarray,
    image_points: np.ndarray,
    config: CharucoBoardConfig,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    markers: int = 0,
    min_corners: int = 6,
) -> BoardObservation:
    """Board pose in the optical frame from ChArUco corners (ids, pixels): solvePnP.

    Raises BoardNotDetected with fewer than `min_corners` corners, corners on one line, or a
    failed PnP.
    """
    ids = np.asarray(ids, int).reshape(-1)
    img = np.asarray(image_points, np.float64).reshape(-1, 2)
    if len(ids) < max(4, min_corners):
        raise BoardNotDetected(
            f'{len(ids)} ChArUco corners found ({markers} markers), need '
            f'at least {max(4, min_corners)}'
        )
    board = config.board()
    if board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        raise BoardNotDetected(f'the {len(ids)} ChArUco corners found lie on one line')
    obj = np.asarray(board.getChessboardCorners(), np.float64)[ids]
    K = np.asarray(K, np.float64).reshape(3, 3)
    dist = np.zeros(5) if dist is None else np.asarray(dist, np.float64).reshape(-1)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if ok:
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    if not ok or not np.all(np.isfinite(tvec)) or float(tvec.ravel()[2]) <= 0.0:
        raise BoardNotDetected(f'solvePnP failed on {len(ids)} corners')
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    T = _transform(cv2.Rodrigues(rvec)[0], tvec)
    return BoardObservation(ids, img, obj, T, rms, markers)


def detect_board(
    image: np.ndarray,
    config: CharucoBoardConfig,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    min_corners: int = 6,
) -> BoardObservation:
    """Detect the ChArUco board in an image and solve its pose in the optical frame.

    The image: HxWx3 uint8 RGB (rgb8) or HxW grey; K 3x3 pixels, dist plumb_bob k1 k2 p1 p2 k3 or
    None.

    Raises BoardNotDetected saying how many markers / corners were found.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise BoardNotDetected(
            f'expected an 8-bit RGB or grey image, got {image.dtype} {image.shape}'
        )
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    charuco = cv2.aruco.CharucoParameters()
    charuco.cameraMatrix = np.asarray(K, np.float64).reshape(3, 3)
    charuco.distCoeffs = np.zeros(5) if dist is None else np.asarray(dist, np.float64)
    charuco.tryRefineMarkers = True
    detector = cv2.aruco.CharucoDetector(config.board(), charuco)
    corners, ids, _marker_corners, marker_ids = detector.detectBoard(grey)
    markers = 0 if marker_ids is None else len(marker_ids)
    if ids is None or corners is None:
        raise BoardNotDetected(f'no ChArUco corners found ({markers} markers)')
    return observe_corners(ids, corners.reshape(-1, 2), config, K, dist, markers, min_corners)


def rotation_spread_deg(rotations: Sequence[np.ndarray]) -> tuple[float, float]:
    """(largest pairwise angle, spread across the main turning axis), degrees.

    The second number is the extent (max - min) of the rotations' log-map vectors about
    their mean, along the second principal direction: near 0 when every rotation turns about
    one axis (hand-eye is then not solvable: the rotation about that axis is unobservable).
    """
    Rs = Rotation.from_matrix(np.asarray(rotations))
    largest = 0.0
    for i, j in itertools.combinations(range(len(Rs)), 2):
        largest = max(largest, float((Rs[i].inv() * Rs[j]).magnitude()))
    mean = Rs.mean()
    v = np.degrees((mean.inv() * Rs).as_rotvec())
    if len(v) < 3:
        return math.degrees(largest), 0.0
    _, _, vt = np.linalg.svd(v - v.mean(axis=0), full_matrices=False)
    proj = v @ vt[1]
    return math.degrees(largest), float(proj.max() - proj.min())


def check_pose_diversity(T_base_tcp: Sequence[np.ndarray], settings: HandEyeSettings) -> None:
    """Refuse (CalibrationRefused) too few poses, too similar rotations or positions."""
    n = len(T_base_tcp)
    if n < settings.min_poses:
        raise CalibrationRefused(f'{n} good poses, need at least {settings.min_poses}')
    largest, across = rotation_spread_deg([T[:3, :3] for T in T_base_tcp])
    need = settings.min_rotation_spread_deg
    if largest < need:
        raise CalibrationRefused(
            f'degenerate poses: the gripper rotations are all within {largest:.1f} deg of each '
            f'other (need {need:.0f} deg); tilt the board more between poses'
        )
    if across < need / 2:
        raise CalibrationRefused(
            f'degenerate poses: the gripper rotations turn about one axis only (spread across '
            f'it {across:.1f} deg, need {need / 2:.0f} deg); tilt about two different axes'
        )
    p = np.array([T[:3, 3] for T in T_base_tcp])
    extent = max(float(np.linalg.norm(a - b)) for a, b in itertools.combinations(p, 2))
    if extent < settings.min_translation_spread:
        raise CalibrationRefused(
            f'degenerate poses: the TCP positions span {extent * 1000:.0f} mm (need '
            f'{settings.min_translation_spread * 1000:.0f} mm); move the board around more'
        )


def _opencv_eye_to_hand(
    T_base_tcp: Sequence[np.ndarray], observations: Sequence[BoardObservation]
) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's robot-world/hand-eye solution mapped to eye-to-hand (see the module docstring)."""
    board_optical = [_inv(o.T_optical_board) for o in observations]  # "world2cam"
    tcp_base = [_inv(T) for T in T_base_tcp]  # "base2gripper"
    R_ob, t_ob, R_bt, t_bt = cv2.calibrateRobotWorldHandEye(
        [T[:3, :3] for T in board_optical],
        [T[:3, 3].reshape(3, 1) for T in board_optical],
        [T[:3, :3] for T in tcp_base],
        [T[:3, 3].reshape(3, 1) for T in tcp_base],
        method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    )
    T_optical_base = _transform(R_ob, t_ob)
    T_board_tcp = _transform(R_bt, t_bt)
    return _inv(T_optical_base), _inv(T_board_tcp)


def _pack(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def _unpack(x: np.ndarray) -> np.ndarray:
    return _transform(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6])


def _project(
    T_optical_board: np.ndarray, obj: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    rvec = cv2.Rodrigues(T_optical_board[:3, :3])[0]
    proj, _ = cv2.projectPoints(obj, rvec, T_optical_board[:3, 3], K, dist)
    return proj.reshape(-1, 2)


def solve_eye_to_hand(
    T_base_tcp: Sequence[np.ndarray],
    observations: Sequence[BoardObservation],
    K: np.ndarray,
    dist: np.ndarray | None = None,
    settings: HandEyeSettings = HandEyeSettings(),
    labels: Sequence[str] | None = None,
    board_centre: np.ndarray | None = None,
    images_without_board: int = 0,
) -> HandEyeResult:
    """Solve T_base_optical and T_tcp_board from paired samples, refined on corner reprojection.

    Pose i: T_base_tcp[i] from FK, observations[i] the board seen at it.

    Raises CalibrationRefused: fewer than settings.min_poses samples (saying how many images had
    no board), degenerate poses (check_pose_diversity), or a pose whose residual is over the
    settings' limits (naming the poses).
    """
    if len(T_base_tcp) != len(observations):
        raise ValueError(f'{len(T_base_tcp)} poses but {len(observations)} observations')
    n = len(observations)
    if n < settings.min_poses:
        seen = (
            f'board detected in {n} of {n + images_without_board} images'
            if images_without_board
            else f'{n} good poses'
        )
        raise CalibrationRefused(f'{seen}, need at least {settings.min_poses}')
    T_base_tcp = [np.asarray(T, float) for T in T_base_tcp]
    check_pose_diversity(T_base_tcp, settings)
    K = np.asarray(K, np.float64).reshape(3, 3)
    dist = np.zeros(5) if dist is None else np.asarray(dist, np.float64).reshape(-1)
    labels = list(labels) if labels is not None else [f'pose {i}' for i in range(n)]
    centre = np.zeros(3) if board_centre is None else np.asarray(board_centre, float)

    X0, Y0 = _opencv_eye_to_hand(T_base_tcp, observations)

    def residuals(x: np.ndarray) -> np.ndarray:
        T_optical_base = _inv(_unpack(x[:6]))
        Y = _unpack(x[6:])
        out = [
            (_project(T_optical_base @ B @ Y, o.object_points, K, dist) - o.image_points).ravel()
            for B, o in zip(T_base_tcp, observations)
        ]
        return np.concatenate(out)

    fit = least_squares(
        residuals,
        np.concatenate([_pack(X0), _pack(Y0)]),
        method='lm',
        x_scale=np.array([0.1] * 3 + [0.1] * 3 + [0.1] * 3 + [0.05] * 3),
    )
    X, Y = _unpack(fit.x[:6]), _unpack(fit.x[6:])

    per_pose: list[PoseResidual] = []
    T_optical_base = _inv(X)
    for i, (B, o) in enumerate(zip(T_base_tcp, observations)):
        predicted = T_optical_base @ B @ Y
        d = _inv(predicted) @ o.T_optical_board
        p_meas = o.T_optical_board[:3, :3] @ centre + o.T_optical_board[:3, 3]
        p_pred = predicted[:3, :3] @ centre + predicted[:3, 3]
        err = _project(predicted, o.object_points, K, dist) - o.image_points
        per_pose.append(
            PoseResidual(
                i,
                labels[i],
                float(np.linalg.norm(p_meas - p_pred) * 1000.0),
                float(np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude())),
                float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
                len(o.ids),
            )
        )
    result = HandEyeResult(X, Y, per_pose, X0, images_without_board)
    bad = [
        r
        for r in per_pose
        if r.translation_mm > settings.max_residual_mm
        or r.rotation_deg > settings.max_residual_deg
        or r.reprojection_px > settings.max_reprojection_px
    ]
    if bad:
        bad.sort(key=lambda r: -r.reprojection_px)
        listed = '; '.join(
            f'{r.label}: {r.translation_mm:.1f} mm {r.rotation_deg:.2f} deg '
            f'{r.reprojection_px:.1f} px'
            for r in bad
        )
        raise CalibrationRefused(
            f'residuals too large at {len(bad)} of {n} poses (limits '
            f'{settings.max_residual_mm:g} mm, {settings.max_residual_deg:g} deg, '
            f'{settings.max_reprojection_px:g} px), worst first: {listed}. One bad pose spoils '
            f'the others: check the board is rigid in the gripper and the arm was still, then '
            f'the board geometry and the camera intrinsics\n{result.report()}'
        )
    return result


@dataclass
class HandEyeCalibrator:
    """Collects (gripper pose, image) samples and solves; counts images without the board."""

    config: CharucoBoardConfig
    K: np.ndarray
    dist: np.ndarray | None = None
    settings: HandEyeSettings = field(default_factory=HandEyeSettings)
    poses: list[np.ndarray] = field(default_factory=list)
    observations: list[BoardObservation] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    missed: list[tuple[str, str]] = field(default_factory=list)  # (label, why)

    def add_image(
        self, image: np.ndarray, T_base_tcp: np.ndarray, label: str | None = None
    ) -> BoardObservation:
        """Detect the board in `image` taken with the TCP at T_base_tcp (4x4, link_base).

        Raises BoardNotDetected (the image is counted as missed) when the board is not found.
        """
        label = label if label is not None else f'pose {len(self.poses) + len(self.missed)}'
        try:
            obs = detect_board(image, self.config, self.K, self.dist, self.settings.min_corners)
        except BoardNotDetected as exc:
            self.missed.append((label, str(exc)))
            raise
        self.add_observation(T_base_tcp, obs, label)
        return obs

    def add_observation(
        self, T_base_tcp: np.ndarray, observation: BoardObservation, label: str | None = None
    ) -> None:
        """Add a sample whose board observation is already made."""
        self.poses.append(np.asarray(T_base_tcp, float))
        self.observations.append(observation)
        self.labels.append(label if label is not None else f'pose {len(self.poses) - 1}')

    def solve(self) -> HandEyeResult:
        """solve_eye_to_hand on the samples so far (raises CalibrationRefused)."""
        if len(self.observations) < self.settings.min_poses and self.missed:
            total = len(self.observations) + len(self.missed)
            which = ', '.join(label for label, _ in self.missed)
            raise CalibrationRefused(
                f'board detected in {len(self.observations)} of {total} images, need at least '
                f'{self.settings.min_poses} ({len(self.missed)} without the board: poses '
                f'{which}; first: {self.missed[0][1]})'
            )
        return solve_eye_to_hand(
            self.poses,
            self.observations,
            self.K,
            self.dist,
            self.settings,
            self.labels,
            self.config.centre,
            len(self.missed),
        )


def paddle_mount(config: CharucoBoardConfig, gap: float = 0.015) -> np.ndarray:
    """T_tcp_board (4x4, m) of the board held as a paddle between the xArm gripper's fingers.

    The plate's top margin is clamped between the finger pads (the fingers close along tool
    y); its printed face looks towards tool -y (at the home pose, tool down, that is link_base
    +y); the squares_y direction (down in the printed image) points out of the gripper along
    tool +z, the chessboard area starting `gap` m beyond link_tcp, centred on the tool axis.
    The sim mounts its board so; on the real robot it is only the starting guess of the
    built-in poses (the calibration solves the real mount).
    """
    R = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # columns: board x, y, z
    centre_in_tcp = np.array([0.0, 0.0, gap + config.size[1] / 2])
    return _transform(R, centre_in_tcp - R @ config.centre)


def look_at_board_poses(
    centre: Sequence[float],
    camera_position: Sequence[float],
    T_tcp_board_guess: np.ndarray,
    config: CharucoBoardConfig,
    count: int = 12,
    tilt_deg: float = 25.0,
    spread: float = 0.1,
    down: Sequence[float] = (0.0, 0.0, -1.0),
) -> list[np.ndarray]:
    """`count` diverse link_tcp targets (4x4 in link_base) that show the board to the camera.

    The board centre goes to `centre` plus offsets up to `spread` m (a 3D pattern: across the
    view, 0.6 x up and down, and in depth), its printed
    face turned towards `camera_position` (m, link_base; a guess within ~0.2 m is enough), its
    y axis (squares_y) as close to `down` as possible, then tilted by up to `tilt_deg` about
    its in-plane axes and turned about its normal (each pose differently). T_tcp_board_guess:
    the nominal board frame in link_tcp (how it is mounted). Deterministic.
    """
    centre = np.asarray(centre, float)
    toward = np.asarray(camera_position, float) - centre
    toward /= np.linalg.norm(toward)
    # Board z points into the board: away from the camera. Board y as close to `down` as the
    # view allows.
    z = -toward
    y = np.asarray(down, float) - np.dot(down, z) * z
    if np.linalg.norm(y) < 1e-6:
        raise ValueError('the camera looks along `down`: choose another down direction')
    y /= np.linalg.norm(y)
    R0 = np.stack([np.cross(y, z), y, z], axis=1)
    # A fixed pattern of (offset direction, tilt about board x, tilt about board y, turn about z).
    pattern = [
        (+1, 0, 0, 1.0, 0.0, 0.0),
        (-1, 0, 0, -1.0, 0.0, 0.3),
        (0, +1, 0, 0.0, 1.0, -0.3),
        (0, -1, 0, 0.0, -1.0, 0.0),
        (0, 0, +1, 0.7, 0.7, 0.5),
        (0, 0, -1, -0.7, -0.7, -0.5),
        (+1, +1, 0, -0.7, 0.7, 0.0),
        (-1, -1, 0, 0.7, -0.7, 0.4),
        (+1, 0, -1, 0.0, 1.0, 0.6),
        (-1, 0, +1, 0.0, -1.0, -0.6),
        (0, +1, +1, 1.0, 0.0, -0.4),
        (0, -1, -1, -1.0, 0.0, 0.4),
        (0, 0, 0, 0.5, -0.5, 0.0),
        (0, 0, 0, -0.5, 0.5, 0.0),
    ]
    T_board_tcp = _inv(np.asarray(T_tcp_board_guess, float))
    poses = []
    for k in range(count):
        ox, oy, oz, ax, ay, az = pattern[k % len(pattern)]
        scale = 1.0 if k < len(pattern) else 0.5
        # Offsets across the view (board x), up/down (board y: the image's short side gets
        # 0.6 of it) and in depth (board z), so the board stays in view wherever the camera is.
        offset = R0 @ (
            np.array([ox, 0.6 * oy, oz], float)
            * spread
            * scale
            / max(1.0, math.sqrt(ox * ox + oy * oy + oz * oz))
        )
        tilt = Rotation.from_rotvec(np.radians(tilt_deg) * scale * np.array([ax, ay, az]))
        R = R0 @ tilt.as_matrix()
        # Board centre at the target; the board frame's origin is a corner.
        T_base_board = _transform(R, centre + offset - R @ config.centre)
        poses.append(T_base_board @ T_board_tcp)
    return poses


class StillnessMonitor:
    """Whether the arm has been at rest for `duration` s (before an image is taken).

    Still = over the last `duration` seconds every joint moved less than `position_range`
    (rad, max - min) and every reported |velocity| stayed under `velocity` (rad/s; NaN or
    missing velocities are not used). Times are the caller's (e.g. receive times, s).
    """

    def __init__(
        self, velocity: float = 0.01, position_range: float = 0.001, duration: float = 0.5
    ) -> None:
        self.velocity = velocity
        self.position_range = position_range
        self.duration = duration
        self._samples: list[tuple[float, np.ndarray]] = []
        self._moving_at: float | None = None  # last time a velocity over the limit came

    def update(
        self, t: float, positions: Sequence[float], velocities: Sequence[float] | None = None
    ) -> None:
        """Add one joint-state sample taken (or received) at time t (s)."""
        q = np.asarray(positions, float)
        if velocities is not None and len(velocities) == len(q):
            v = np.abs(np.asarray(velocities, float))
            if np.any(v[np.isfinite(v)] >= self.velocity):
                self._moving_at = t
        self._samples.append((t, q))
        keep = t - 4.0 * self.duration - 2.0
        while len(self._samples) > 2 and self._samples[1][0] < keep:
            self._samples.pop(0)

    def reset(self) -> None:
        """Forget every sample (after a new motion was started)."""
        self._samples.clear()
        self._moving_at = None

    def moved_since(self, t: float) -> bool:
        """Return True when a sample from time t on shows motion; missing samples are no evidence.

        Motion: a velocity over the limit, or the joints spreading over more than position_range.
        """
        if self._moving_at is not None and self._moving_at >= t:
            return True
        window = np.array([q for ts, q in self._samples if ts >= t])
        return bool(
            len(window) > 1
            and np.any(window.max(axis=0) - window.min(axis=0) >= self.position_range)
        )

    def latest(self) -> float | None:
        """Time of the newest sample."""
        return self._samples[-1][0] if self._samples else None

    def is_still(self, now: float) -> bool:
        """Return True when the samples of the last `duration` s show the arm at rest."""
        if not self._samples or self._samples[0][0] > now - self.duration:
            return False  # not watched long enough
        if self._moving_at is not None and self._moving_at > now - self.duration:
            return False
        window = np.array([q for t, q in self._samples if t >= now - self.duration])
        if len(window) < 2:
            return False
        return bool(np.all(window.max(axis=0) - window.min(axis=0) < self.position_range))
