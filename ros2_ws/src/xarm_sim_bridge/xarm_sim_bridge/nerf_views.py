"""The ring of extra cameras the sim renders for GNFactor's neural-field targets (no ROS).

The paper supervises its feature field with many views of each keyframe; the sim renders N
views on a horizontal ring around the workspace, each looking at the workspace centre. The
robot's input camera is unchanged (the single front RealSense-like camera).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .camera_model import PinholeCamera, look_at


def ring_poses(
    count: int,
    centre: Sequence[float] = (0.45, 0.0, 0.1),
    radius: float = 0.7,
    height: float = 0.5,
    start_angle: float = 0.0,
) -> list[np.ndarray]:
    """T_base_optical (4x4, link_base, metres) of `count` cameras evenly spaced on a ring.

    Camera k sits at centre + radius * (cos a_k, sin a_k) in x, y with a_k = start_angle +
    2 pi k / count (radians, about link_base z, 0 = +x: in front of the robot) and z = `height`
    (metres above the table top z = 0), looking at `centre`, image up ~ link_base +z.
    """
    if count < 0:
        raise ValueError(f'nerf view count must be >= 0, got {count}')
    if radius <= 0:
        raise ValueError(f'nerf ring radius must be > 0 m, got {radius}')
    c = np.asarray(centre, float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f'nerf ring centre must be 3 finite numbers (m), got {centre!r}')
    out = []
    for k in range(count):
        a = start_angle + 2.0 * np.pi * k / count
        eye = np.array([c[0] + radius * np.cos(a), c[1] + radius * np.sin(a), height])
        out.append(look_at(eye, c))
    return out


def ring_cameras(
    count: int,
    width: int,
    height_px: int,
    focal_length: float,
    centre: Sequence[float] = (0.45, 0.0, 0.1),
    radius: float = 0.7,
    height: float = 0.5,
) -> list[PinholeCamera]:
    """Pinhole cameras (fx = fy = focal_length px, centred principal point) on `ring_poses`."""
    return [
        PinholeCamera.centred(width, height_px, focal_length, T)
        for T in ring_poses(count, centre, radius, height)
    ]
