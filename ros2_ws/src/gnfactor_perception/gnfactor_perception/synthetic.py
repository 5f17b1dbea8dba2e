"""Analytic RGB-D scenes (boxes and planes, ray cast): known answers for tests and benchmarks.

No ROS. Frames as everywhere in this package: link_base, metres; cameras are pinhole with the
optical frame x right, y down, z forward; depth is the optical z of the first hit (0 = no hit).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gnfactor_perception.calibration import look_at  # noqa: F401 (re-exported for test scenes)
from gnfactor_perception.voxelization import CameraFrame, pixel_rays


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [lower, upper] in link_base (m) of one RGB colour (uint8 values)."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    color: tuple[int, int, int] = (200, 40, 40)


@dataclass(frozen=True)
class Plane:
    """Infinite plane through `point` with normal `normal` (link_base, m)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    color: tuple[int, int, int] = (120, 120, 120)


def pinhole(
    width: int,
    height: int,
    fx: float,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
) -> np.ndarray:
    """K (3x3) with the principal point at the image centre unless given (pixels)."""
    fy = fx if fy is None else fy
    cx = (width - 1) / 2.0 if cx is None else cx
    cy = (height - 1) / 2.0 if cy is None else cy
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def render(
    shapes: Sequence[Box | Plane],
    K: np.ndarray,
    T_base_optical: np.ndarray,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8 (H, W, 3), depth float32 (H, W) metres, 0 where nothing is hit)."""
    T = np.asarray(T_base_optical, dtype=np.float64)
    rays = T[:3, :3] @ pixel_rays(K, height, width)  # base-frame rays with optical z = 1
    origin = T[:3, 3]
    best = np.full(rays.shape[1], np.inf)
    color = np.zeros((rays.shape[1], 3), np.uint8)
    for shape in shapes:
        s = _hit(shape, origin, rays)
        closer = s < best
        best[closer] = s[closer]
        color[closer] = shape.color
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    return color.reshape(height, width, 3), depth.reshape(height, width)


def _hit(shape: Box | Plane, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Ray parameter (= optical depth) of the first hit in front of the camera, inf if none."""
    with np.errstate(divide='ignore', invalid='ignore'):
        if isinstance(shape, Plane):
            n = np.asarray(shape.normal, dtype=np.float64)
            s = ((np.asarray(shape.point) - origin) @ n) / (n @ rays)
            return np.where(s > 0, s, np.inf)
        lo = (np.asarray(shape.lower)[:, None] - origin[:, None]) / rays
        hi = (np.asarray(shape.upper)[:, None] - origin[:, None]) / rays
        near = np.nanmax(np.minimum(lo, hi), axis=0)
        far = np.nanmin(np.maximum(lo, hi), axis=0)
    return np.where((near <= far) & (near > 0), near, np.inf)


def camera_frame_of(
    shapes: Sequence[Box | Plane],
    K: np.ndarray,
    T_base_optical: np.ndarray,
    width: int,
    height: int,
    name: str = 'camera',
) -> CameraFrame:
    """Render a CameraFrame of the shapes."""
    rgb, depth = render(shapes, K, T_base_optical, width, height)
    return CameraFrame(rgb, depth, K, T_base_optical, name)


def realsense_like(
    depth: np.ndarray,
    rng: np.random.Generator,
    sigma_at_1m: float = 0.002,
    hole_fraction: float = 0.05,
) -> np.ndarray:
    """Depth (m) with RealSense-like faults: noise growing with depth^2, holes (0), mm steps."""
    noisy = depth + rng.normal(0.0, 1.0, depth.shape) * sigma_at_1m * depth.astype(np.float64) ** 2
    noisy = np.where(depth > 0, noisy, 0.0)
    noisy[rng.random(depth.shape) < hole_fraction] = 0.0
    return (np.round(np.clip(noisy, 0.0, 65.535) * 1000.0) / 1000.0).astype(np.float32)


def to_16uc1(depth: np.ndarray) -> np.ndarray:
    """Depth in metres to realsense's 16UC1 millimetres (uint16, 0 = none)."""
    return np.round(np.clip(np.nan_to_num(depth, nan=0.0, posinf=0.0), 0, 65.535) * 1000.0).astype(
        np.uint16
    )


def table_top_scene() -> list[Box | Plane]:
    """Return a table (z = 0) with a few boxes in front of the robot, inside the default bounds."""
    return [
        Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (150, 120, 90)),
        Box((0.45, -0.15, 0.0), (0.55, -0.05, 0.12), (200, 30, 30)),
        Box((0.6, 0.05, 0.0), (0.7, 0.2, 0.06), (30, 160, 40)),
        Box((0.75, -0.3, 0.0), (0.8, -0.25, 0.2), (40, 60, 200)),
    ]
