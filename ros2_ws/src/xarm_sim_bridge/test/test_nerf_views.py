"""Core tests of xarm_sim_bridge.nerf_views: the ring of neural-field target cameras."""

from __future__ import annotations

import numpy as np
import pytest

from xarm_sim_bridge.nerf_views import ring_cameras, ring_poses


def test_ring_cameras_sit_on_the_ring_and_look_at_the_centre():
    centre = np.array([0.45, 0.0, 0.1])
    poses = ring_poses(8, centre, radius=0.7, height=0.5)
    assert len(poses) == 8
    for k, T in enumerate(poses):
        eye = T[:3, 3]
        assert np.hypot(*(eye[:2] - centre[:2])) == pytest.approx(0.7)
        assert eye[2] == pytest.approx(0.5)
        assert np.arctan2(eye[1], eye[0] - centre[0]) == pytest.approx(
            np.arctan2(np.sin(2 * np.pi * k / 8), np.cos(2 * np.pi * k / 8))
        )
        z = T[:3, 2]  # optical axis
        assert np.allclose(z, (centre - eye) / np.linalg.norm(centre - eye))
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3)) and np.linalg.det(T[:3, :3]) > 0
        assert T[:3, 1] @ np.array([0.0, 0.0, 1.0]) < 0  # image y (down) points down
    cams = ring_cameras(4, 128, 128, 110.0, centre)
    for cam in cams:  # the centre projects onto the principal point
        assert np.allclose(cam.project(centre), [63.5, 63.5])
    assert ring_poses(0) == []
    with pytest.raises(ValueError, match='radius'):
        ring_poses(3, radius=0.0)
