"""Pinhole camera <-> pybullet OpenGL matrices, exact both ways (no ROS).

Conventions: K is the ROS/OpenCV intrinsic matrix (pixels; the centre of pixel (0, 0) is at
u = v = 0). The camera pose is the optical frame (x right, y down, z forward) in link_base, which
is the pybullet world. Depth images are z-depth in the optical frame (as realsense aligned depth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# One look_at for the sim and perception's test scenes (re-exported here for the sim's users).
from gnfactor_perception.calibration import look_at  # noqa: F401

# Optical frame (x right, y down, z forward) -> OpenGL camera frame (x right, y up, z back).
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class PinholeCamera:
    """Intrinsics (pixels), image size, clip planes (m) and the optical frame pose in link_base."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    T_base_optical: np.ndarray  # 4x4
    near: float = 0.05
    far: float = 4.0

    @classmethod
    def centred(
        cls, width: int, height: int, focal_length: float, T_base_optical: np.ndarray, **kwargs
    ) -> 'PinholeCamera':
        """Make a camera with fx = fy = focal_length and the principal point at the image centre."""
        return cls(
            width,
            height,
            focal_length,
            focal_length,
            (width - 1) / 2.0,
            (height - 1) / 2.0,
            np.asarray(T_base_optical, float),
            **kwargs,
        )

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def projection_matrix(self) -> list[float]:
        """Return pybullet's projectionMatrix (OpenGL, column-major) that renders exactly K.

        pybullet's TinyRenderer (3.2.7) samples pixel column i at window x = i and returns row
        j = h - 1 - window y, so in its window coordinates OpenCV's (cx, cy) is (cx, cy + 1).
        test_camera_model.py checks this by rendering markers at known 3D points.
        """
        w, h, n, f = self.width, self.height, self.near, self.far
        cx, cy = self.cx, self.cy + 1.0
        P = np.array(
            [
                [2 * self.fx / w, 0.0, 1.0 - 2 * cx / w, 0.0],
                [0.0, 2 * self.fy / h, 2 * cy / h - 1.0, 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return P.T.reshape(-1).tolist()

    def view_matrix(self) -> list[float]:
        """Return pybullet's viewMatrix (OpenGL, column-major): world -> GL camera."""
        T_base_gl = np.asarray(self.T_base_optical, float) @ _OPTICAL_TO_GL
        return np.linalg.inv(T_base_gl).T.reshape(-1).tolist()

    def depth_from_buffer(self, buffer: np.ndarray) -> np.ndarray:
        """Metric z-depth (m, float32) from pybullet's [0, 1] depth buffer; 0 where nothing hit."""
        d = np.asarray(buffer, np.float64)
        z = self.far * self.near / (self.far - (self.far - self.near) * d)
        z[d >= 1.0 - 1e-7] = 0.0
        return z.astype(np.float32)

    def project(self, point_base: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of a 3D point given in link_base (m)."""
        p = np.linalg.inv(self.T_base_optical) @ np.append(np.asarray(point_base, float), 1.0)
        uvw = self.K @ p[:3]
        return uvw[:2] / uvw[2]
