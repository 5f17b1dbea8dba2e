"""Eye-to-hand calibration (gnfactor_perception.hand_eye) on synthetic data with a known answer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gnfactor_perception import hand_eye as he
from gnfactor_perception.calibration import look_at

CONFIG = he.CharucoBoardConfig()
# The sim's camera (sim.yaml: camera_position, camera_target, 640x480, f 615 px).
CAMERA = (1.1, 0.0, 0.55)
T_BASE_OPTICAL = look_at(CAMERA, (0.45, 0.0, 0.05))
K = np.array([[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]])
CENTRE = (0.55, 0.0, 0.22)


def true_mount() -> np.ndarray:
    """Return the real board mount: the nominal paddle mount, 4 mm and 2 deg off.

    As if clamped a little crooked, so the solver cannot lean on the nominal one.
    """
    off = np.eye(4)
    off[:3, :3] = Rotation.from_euler('xyz', [1.0, -2.0, 1.5], degrees=True).as_matrix()
    off[:3, 3] = [0.003, -0.002, 0.002]
    return he.paddle_mount(CONFIG) @ off


def angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


def pose_error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(mm, deg) between two 4x4 transforms."""
    d = np.linalg.inv(B) @ A
    return float(np.linalg.norm(d[:3, 3]) * 1000), angle_deg(d[:3, :3])


def project_corners(T_optical_board: np.ndarray) -> np.ndarray:
    obj = CONFIG.board().getChessboardCorners()
    p = obj @ T_optical_board[:3, :3].T + T_optical_board[:3, 3]
    uv = p @ K.T
    return uv[:, :2] / uv[:, 2:]


def synthetic_samples(poses, mount, pixel_noise=0.0, fk_noise_m=0.0, fk_noise_deg=0.0, seed=0):
    """Return (T_base_tcp as the robot reports it, observations) for the poses.

    Corners projected through the true loop with Gaussian pixel noise, PnP as in the node; FK
    perturbed by small motions.
    """
    rng = np.random.default_rng(seed)
    reported, observations = [], []
    for B in poses:
        uv = project_corners(np.linalg.inv(T_BASE_OPTICAL) @ B @ mount)
        uv = uv + rng.normal(0.0, pixel_noise, uv.shape)
        observations.append(he.observe_corners(np.arange(len(uv)), uv, CONFIG, K))
        noise = np.eye(4)
        noise[:3, :3] = Rotation.from_rotvec(
            rng.normal(0.0, np.radians(fk_noise_deg), 3)
        ).as_matrix()
        noise[:3, 3] = rng.normal(0.0, fk_noise_m, 3)
        reported.append(B @ noise)
    return reported, observations


def builtin_poses(count=12, mount=None):
    return he.look_at_board_poses(
        CENTRE, CAMERA, he.paddle_mount(CONFIG) if mount is None else mount, CONFIG, count=count
    )


def test_opencv_convention_gives_the_exact_answer_without_noise():
    mount = true_mount()
    poses, obs = synthetic_samples(builtin_poses(), mount)
    result = he.solve_eye_to_hand(poses, obs, K, board_centre=CONFIG.centre)
    # The linear OpenCV answer alone (before refinement) is exact on exact data: the mapping
    # of eye-to-hand onto calibrateRobotWorldHandEye's arguments is right.
    t, a = pose_error(result.initial_T_base_optical, T_BASE_OPTICAL)
    assert t < 1e-3 and a < 1e-4, (t, a)
    t, a = pose_error(result.T_base_optical, T_BASE_OPTICAL)
    assert t < 1e-3 and a < 1e-4, (t, a)
    t, a = pose_error(result.T_tcp_board, mount)
    assert t < 1e-3 and a < 1e-4, (t, a)
    assert max(r.reprojection_px for r in result.residuals) < 1e-3


def test_recovers_camera_and_board_mount_from_noisy_poses():
    mount = true_mount()
    # Corner noise 0.2 px (subpixel ChArUco corners), arm repeatability 0.05 mm / 0.01 deg.
    poses, obs = synthetic_samples(
        builtin_poses(), mount, pixel_noise=0.2, fk_noise_m=5e-5, fk_noise_deg=0.01, seed=3
    )
    result = he.solve_eye_to_hand(poses, obs, K, board_centre=CONFIG.centre)
    t, a = pose_error(result.T_base_optical, T_BASE_OPTICAL)
    assert t < 1.0 and a < 0.1, f'camera {t:.2f} mm {a:.3f} deg from the truth'
    t, a = pose_error(result.T_tcp_board, mount)
    assert t < 1.0 and a < 0.2, f'board mount {t:.2f} mm {a:.3f} deg from the truth'
    assert len(result.residuals) == 12
    for r in result.residuals:
        assert 0.0 < r.reprojection_px < 1.0 and r.translation_mm < 5.0 and r.rotation_deg < 2.0
    report = result.report()
    assert 'pose 11' in report and 'T_base_optical' in report
    np.testing.assert_allclose(result.translation, T_BASE_OPTICAL[:3, 3], atol=1e-3)
    q = np.array(result.rotation_xyzw)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9


def test_refinement_beats_the_linear_answer_with_noise():
    poses, obs = synthetic_samples(builtin_poses(), true_mount(), pixel_noise=0.3, seed=5)
    result = he.solve_eye_to_hand(poses, obs, K, board_centre=CONFIG.centre)
    refined = pose_error(result.T_base_optical, T_BASE_OPTICAL)[0]
    linear = pose_error(result.initial_T_base_optical, T_BASE_OPTICAL)[0]
    assert refined < linear


def test_too_few_poses_are_refused():
    poses, obs = synthetic_samples(builtin_poses(7), true_mount())
    with pytest.raises(he.CalibrationRefused, match='7 good poses, need at least 8'):
        he.solve_eye_to_hand(poses, obs, K)


def test_similar_rotations_are_refused():
    # Twelve positions, one orientation (within 2 deg): the rotation is unobservable.
    base = builtin_poses(1)[0]
    poses = []
    for k in range(12):
        T = base.copy()
        T[:3, 3] += np.array([0.05 * np.cos(k), 0.05 * np.sin(k), 0.02 * (k % 3 - 1)])
        T[:3, :3] = T[:3, :3] @ Rotation.from_euler('z', 2.0 * (k % 2), degrees=True).as_matrix()
        poses.append(T)
    poses, obs = synthetic_samples(poses, true_mount())
    with pytest.raises(
        he.CalibrationRefused,
        match=r'degenerate poses: the gripper rotations '
        r'are all within 2\.0 deg',
    ):
        he.solve_eye_to_hand(poses, obs, K)


def test_rotations_about_one_axis_only_are_refused():
    base = builtin_poses(1)[0]
    poses = []
    for k in range(10):
        T = base.copy()
        # Turning about the tool z axis only, 0..45 deg, moving around.
        T[:3, :3] = T[:3, :3] @ Rotation.from_euler('z', 5.0 * k, degrees=True).as_matrix()
        T[:3, 3] += np.array([0.0, 0.01 * k - 0.05, 0.01 * (k % 4)])
        poses.append(T)
    largest, across = he.rotation_spread_deg([T[:3, :3] for T in poses])
    assert largest == pytest.approx(45.0) and across < 1e-6
    with pytest.raises(he.CalibrationRefused, match='turn about one axis only'):
        he.check_pose_diversity(poses, he.HandEyeSettings())


def test_small_translations_are_refused():
    poses = [T.copy() for T in builtin_poses()]
    centre = np.mean([T[:3, 3] for T in poses], axis=0)
    for T in poses:  # the same rotations, positions squeezed into 2 cm
        T[:3, 3] = centre + 0.1 * (T[:3, 3] - centre)
    with pytest.raises(he.CalibrationRefused, match=r'TCP positions span \d+ mm \(need 50 mm\)'):
        he.check_pose_diversity(poses, he.HandEyeSettings())


def test_a_pose_that_does_not_fit_is_refused_by_its_residual():
    poses, obs = synthetic_samples(builtin_poses(), true_mount(), pixel_noise=0.2, seed=1)
    poses[4] = poses[4].copy()
    poses[4][:3, 3] += [0.0, 0.03, 0.0]  # the board slipped 3 cm in the gripper at pose 4
    with pytest.raises(
        he.CalibrationRefused,
        match=r'residuals too large at \d+ of 12 poses '
        r'\(limits 10 mm, 3 deg, 2 px\), worst '
        r'first: pose 4: ',
    ):
        he.solve_eye_to_hand(poses, obs, K, board_centre=CONFIG.centre)


def warp_board_image(T_optical_board: np.ndarray, size=(640, 480)) -> np.ndarray:
    """Render an RGB image of the board at a pose: the printed image warped by its homography."""
    ppm = 3000.0
    margin = 0.01
    board = CONFIG.image(ppm, margin)
    # Board point (x, y, 0) <- texture pixel (u, v): x = u / ppm - margin (pixel centres).
    S = np.array([[1 / ppm, 0, -margin], [0, 1 / ppm, -margin], [0, 0, 1]])
    H = (
        K
        @ np.column_stack([T_optical_board[:3, 0], T_optical_board[:3, 1], T_optical_board[:3, 3]])
        @ S
    )
    grey = cv2.warpPerspective(board, H, size, flags=cv2.INTER_AREA, borderValue=90)
    return np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))


def test_detect_board_in_an_image_recovers_its_pose():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('xyz', [15, -20, 5], degrees=True).as_matrix()
    T[:3, 3] = [-0.12, -0.08, 0.7]
    obs = he.detect_board(warp_board_image(T), CONFIG, K)
    assert len(obs.ids) == 24 and obs.markers == 17
    assert obs.reprojection_rms < 0.5
    t, a = pose_error(obs.T_optical_board, T)
    assert t < 3.0 and a < 0.5, (t, a)


def test_images_without_the_board_are_counted_and_refused():
    cal = he.HandEyeCalibrator(CONFIG, K)
    poses = builtin_poses()
    blank = np.full((480, 640, 3), 128, np.uint8)
    for k, B in enumerate(poses):
        T_ob = np.linalg.inv(T_BASE_OPTICAL) @ B @ true_mount()
        image = warp_board_image(T_ob) if k % 2 == 0 else blank
        if k % 2:
            with pytest.raises(
                he.BoardNotDetected, match=r'no ChArUco corners found \(0 markers\)'
            ):
                cal.add_image(image, B, label=f'p{k}')
        else:
            cal.add_image(image, B, label=f'p{k}')
    assert len(cal.observations) == 6 and len(cal.missed) == 6
    with pytest.raises(
        he.CalibrationRefused,
        match=r'board detected in 6 of 12 images, need at least 8 \(6 without '
        r'the board: poses p1, p3, p5, p7, p9, p11',
    ):
        cal.solve()


def test_builtin_poses_show_the_whole_board_to_the_sim_camera():
    mount = he.paddle_mount(CONFIG)
    poses = builtin_poses(14)
    for B in poses:
        T_ob = np.linalg.inv(T_BASE_OPTICAL) @ B @ mount
        uv = project_corners(T_ob)
        assert np.all((uv > 20) & (uv < [620, 460])), uv
        # The printed face looks at the camera: the board z (into the plate) points away.
        to_camera = -T_ob[:3, 3] / np.linalg.norm(T_ob[:3, 3])
        assert np.dot(T_ob[:3, 2], to_camera) < -np.cos(np.radians(50))
    he.check_pose_diversity(poses, he.HandEyeSettings())


@pytest.mark.parametrize(
    'kwargs, message',
    [
        (dict(marker_length=0.04), 'marker_length must be in'),
        (dict(squares_x=1), 'at least 2x2 squares'),
        (dict(dictionary='DICT_9X9_1'), 'unknown ArUco dictionary'),
    ],
)
def test_bad_board_geometry_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        he.CharucoBoardConfig(**kwargs)


def test_board_image_has_the_printed_scale():
    image = CONFIG.image(2000.0, margin=0.01)
    assert image.shape == (round(0.175 * 2000) + 40, round(0.245 * 2000) + 40)
    assert image.dtype == np.uint8 and image[0, 0] == 255


def test_stillness_needs_the_whole_window_at_rest():
    m = he.StillnessMonitor(velocity=0.01, position_range=0.001, duration=0.5)
    assert not m.is_still(0.0)
    for k in range(100):  # moving for 0.5 s, then at rest
        t = 0.01 * k
        q = [min(t, 0.5) * 0.2] * 6
        m.update(t, q, [0.2 if t < 0.5 else 0.0] * 6)
    assert not m.is_still(0.99)  # moving until 0.5 s: rest only 0.49 s long
    m.update(1.01, [0.1] * 6, [0.0] * 6)
    assert m.is_still(1.01)
    assert not m.moved_since(0.6)
    assert m.moved_since(0.4) and m.latest() == 1.01
    m.update(1.02, [0.1] * 5 + [0.1015], [0.0] * 6)  # creeping with zero reported velocity
    assert not m.is_still(1.02) and m.moved_since(0.6)
    m.reset()
    assert not m.is_still(1.02)
    for k in range(60):  # NaN velocities (as xarm_api's gripper joints) are not used
        m.update(2.0 + 0.01 * k, [0.3] * 6, [float('nan')] * 6)
    assert m.is_still(2.59)
