"""The CameraInfo K must match what pybullet renders: project known 3D points and look."""

import numpy as np
import pybullet as pb
import pytest

from xarm_sim_bridge.camera_model import PinholeCamera, look_at
from xarm_sim_bridge.sim_world import SimConfig, SimWorld


@pytest.fixture(scope='module')
def world():
    w = SimWorld(SimConfig())
    yield w
    w.close()


def _marker(world, position, radius):
    visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=radius, physicsClientId=world.client)
    return pb.createMultiBody(0, -1, visual, position, physicsClientId=world.client)


@pytest.mark.parametrize(
    'width, height, focal, cx_shift',
    [(640, 480, 615.0, 0.0), (128, 128, 110.0, 0.0), (160, 120, 150.0, 7.0)],
)
def test_projected_point_lands_on_the_rendered_pixel(world, width, height, focal, cx_shift):
    T = look_at([1.1, 0.0, 0.55], [0.45, 0.0, 0.05])
    cam = PinholeCamera.centred(width, height, focal, T)
    cam.cx += cx_shift  # an off-centre principal point must be honoured too
    for point in ([0.45, 0.0, 0.05], [0.55, 0.15, 0.2], [0.35, -0.2, 0.1]):
        body = _marker(world, point, radius=6 * 0.9 / focal)  # ~6 px radius
        try:
            # The segmentation mask gives the marker's exact pixel coverage (no shading bias).
            _, _, _, _, seg = pb.getCameraImage(
                cam.width,
                cam.height,
                viewMatrix=cam.view_matrix(),
                projectionMatrix=cam.projection_matrix(),
                renderer=pb.ER_TINY_RENDERER,
                physicsClientId=world.client,
            )
        finally:
            pb.removeBody(body, physicsClientId=world.client)
        mask = np.asarray(seg).reshape(cam.height, cam.width) == body
        assert mask.sum() > 3, 'marker not visible'
        v, u = np.nonzero(mask)
        expected = cam.project(np.array(point))
        # Centroid of a small sphere's disc = projection of its centre, to sub-pixel accuracy.
        assert abs(u.mean() - expected[0]) < 0.5 and abs(v.mean() - expected[1]) < 0.5, (
            u.mean(),
            v.mean(),
            expected,
        )


def test_depth_is_metric_z_depth(world):
    # Looking straight down from 1.0 m at the table top (z = 0): depth = 1.0 m everywhere.
    T = look_at([0.4, 0.0, 1.0], [0.4, 0.0, 0.0], up=np.array([1.0, 0.0, 0.0]))
    cam = PinholeCamera.centred(64, 48, 60.0, T)
    world.reset()
    _, depth = world.render(cam)
    table = depth[depth > 0]
    # The arm may cover part of the view; most pixels see the table.
    assert (np.abs(table - 1.0) < 0.002).mean() > 0.5


def test_look_at_builds_an_optical_frame():
    T = look_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.5])
    np.testing.assert_allclose(T[:3, 2], [-1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0)
