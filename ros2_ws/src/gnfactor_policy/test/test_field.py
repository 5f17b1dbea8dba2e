import math

import numpy as np
import torch

from gnfactor_perception.calibration import look_at
from gnfactor_policy.config import FieldConfig, GNFactorConfig
from gnfactor_policy.field import (
    NeuralFeatureField,
    PositionalEncoding,
    camera_rays,
    field_losses,
    render_rays,
    sample_volume,
)

SIGMA, R = 3.0, 0.5
COLOUR = torch.tensor([0.2, 0.6, 0.9])
FEAT = torch.tensor([1.0, -2.0])


def sphere_field(centre):
    def fn(points, dirs):
        c = torch.tensor(centre, dtype=points.dtype)
        inside = ((points - c).norm(dim=-1) < R).to(points.dtype)
        rgb = COLOUR.to(points.dtype).expand(points.shape[:-1] + (3,))
        return rgb, SIGMA * inside, FEAT.to(points.dtype).expand(points.shape[:-1] + (2,))

    return fn


def closed_form(chord, t_entry, dnorm):
    e = math.exp(-SIGMA * chord)
    opacity = 1.0 - e
    depth = t_entry * opacity + (1.0 / SIGMA - e * (chord + 1.0 / SIGMA)) / dnorm
    return opacity, depth


def test_rendering_a_sphere_matches_the_closed_form():
    cfg = FieldConfig(n_coarse=4000, n_fine_depth=0, n_fine_uniform=0, near=0.1, far=4.0)
    cases = [  # (direction, centre, offset of the ray from the centre)
        ((0.0, 0.0, 1.0), (0.0, 0.0, 2.0), 0.0),
        ((0.3, 0.0, 1.0), (0.6, 0.0, 2.0), 0.0),
        ((0.0, 0.0, 1.0), (0.3, 0.0, 2.0), 0.3),
    ]
    for d, c, h in cases:
        d_t = torch.tensor([[d]], dtype=torch.float64)
        res = render_rays(
            sphere_field(c), torch.zeros(1, 1, 3, dtype=torch.float64), d_t, cfg, stratified=False
        )['coarse']
        dn = float(d_t.norm())
        chord = 2 * math.sqrt(R**2 - h**2)
        t_centre = c[2]  # optical z of the sphere centre along the ray
        opacity, depth = closed_form(chord, t_centre - (chord / 2) / dn, dn)
        assert abs(float(res.acc) - opacity) < 2e-3
        assert torch.allclose(res.rgb[0, 0].float(), COLOUR * opacity, atol=2e-3)
        assert torch.allclose(res.feat[0, 0].float(), FEAT * opacity, atol=5e-3)
        assert abs(float(res.depth) - depth) < 5e-3
    # A ray that misses renders nothing.
    miss = render_rays(
        sphere_field((2.0, 0.0, 2.0)),
        torch.zeros(1, 1, 3),
        torch.tensor([[[0.0, 0.0, 1.0]]]),
        cfg,
        stratified=False,
    )['coarse']
    assert float(miss.acc) < 1e-6


def test_fine_pass_samples_around_the_depth_and_sorted():
    cfg = FieldConfig(n_coarse=64, n_fine_depth=32, n_fine_uniform=32, depth_std=0.01)
    res = render_rays(
        sphere_field((0.0, 0.0, 2.0)),
        torch.zeros(1, 4, 3),
        torch.tensor([0.0, 0.0, 1.0]).expand(1, 4, 3),
        cfg,
        depth_hint=torch.tensor([[1.5, 1.5, 0.0, 0.0]]),
    )
    t = res['fine'].t
    assert t.shape == (1, 4, 128)
    assert torch.all(t[..., 1:] >= t[..., :-1])
    near_depth = ((t[0, :2] - 1.5).abs() < 0.05).sum(-1)
    assert torch.all(near_depth >= 30)
    # Without a measured depth the guide is the coarse expected depth (entry of the sphere, ~1.8 m).
    near_exp = ((t[0, 2:] - 1.83).abs() < 0.1).sum(-1)
    assert torch.all(near_exp >= 30)
    losses = field_losses(res, torch.zeros(1, 4, 3), torch.zeros(1, 4, 2))
    assert set(losses) == {'rgb', 'feat'} and losses['rgb'] > 0


def test_trilinear_sampling_axis_order():
    bounds = [0.0, -1.0, 2.0, 1.0, 1.0, 5.0]  # different extents per axis catch any swap
    n = 10
    lo, hi = np.array(bounds[:3]), np.array(bounds[3:])
    centres = [lo[a] + (hi[a] - lo[a]) * (np.arange(n) + 0.5) / n for a in range(3)]
    cx, cy, cz = np.meshgrid(*centres, indexing='ij')  # volume laid out [X, Y, Z]
    vol = torch.tensor(np.stack([cx, cy, cz])[None], dtype=torch.float32)
    rng = np.random.default_rng(0)
    res = (hi - lo) / n
    pts = rng.uniform(lo + res, hi - res, (1, 200, 3))  # inside the outer half-cells (linear there)
    out = sample_volume(vol, torch.tensor(pts, dtype=torch.float32), bounds)
    assert torch.allclose(out, torch.tensor(pts, dtype=torch.float32), atol=1e-4)


def test_positional_encoding_and_field_input_width():
    pe = PositionalEncoding(6, 1.5)
    x = torch.rand(5, 3)
    y = pe(x)
    assert y.shape == (5, 39) and torch.equal(y[:, :3], x)
    assert torch.allclose(y[:, 3], torch.sin(x[:, 0] * 1.5))
    cfg = GNFactorConfig.from_yaml('full')
    with torch.device('meta'):
        f = NeuralFeatureField(cfg.field, cfg.model.volume_channels, cfg.model.scene_bounds)
    assert f.in_dim == 170 and f.lin_out.out_features == 516


def test_camera_rays_hit_the_projected_point():
    T = look_at((0.5, 0.4, 1.2), (0.7, 0.0, 0.2))
    K = np.array([[300.0, 0, 63.5], [0, 310.0, 60.0], [0, 0, 1]])
    P = np.array([0.65, 0.05, 0.3])
    pc = np.linalg.inv(T) @ np.append(P, 1.0)
    uv = (K @ pc[:3])[:2] / pc[2]
    o, d = camera_rays(torch.tensor(K), torch.tensor(T), torch.tensor(np.array([[uv]])))
    hit = o[0, 0] + d[0, 0] * pc[2]
    assert torch.allclose(hit, torch.tensor(P), atol=1e-9)
