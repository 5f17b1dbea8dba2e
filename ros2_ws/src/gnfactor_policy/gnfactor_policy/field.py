"""Generalizable neural feature field and volume rendering (training only).

A 3D point p (metres, link_base) is described by the trilinearly sampled encoder volume at p, a
positional encoding of p normalised to [-1, 1] by the scene bounds, and the unit view direction.
An MLP maps that to RGB (sigmoid), density (ReLU, per metre) and a feature vector distilled from
a 2D teacher. Cameras: pinhole K, extrinsics T_base_optical (4x4, link_base <- optical frame,
optical x right, y down, z forward). Ray parameter t is the optical-frame z depth (metres), so
rendered depth compares directly with a depth image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from .config import FieldConfig

FieldFn = Callable[[torch.Tensor, torch.Tensor], Tuple[torch.Tensor, torch.Tensor, torch.Tensor]]


def normalize_points(points: torch.Tensor, bounds: Sequence[float]) -> torch.Tensor:
    """Points (..., 3) in metres -> [-1, 1] per axis over the scene bounds (min -> -1, max -> 1)."""
    b = torch.as_tensor(bounds, dtype=points.dtype, device=points.device)
    return (points - b[:3]) / (b[3:] - b[:3]) * 2.0 - 1.0


def sample_volume(
    volume: torch.Tensor, points: torch.Tensor, bounds: Sequence[float]
) -> torch.Tensor:
    """Trilinear sample of volume [B, C, X, Y, Z] at points [B, N, 3] (metres) -> [B, N, C].

    grid_sample reads the *last* grid coordinate as the first spatial axis (X), so the normalised
    (x, y, z) is passed reversed as (z, y, x). align_corners=False matches cell-centred voxels:
    the centre of cell i is min + res*(i + 0.5). Points outside the bounds read zeros.
    """
    g = normalize_points(points, bounds).flip(-1)
    out = F.grid_sample(
        volume,
        g[:, :, None, None, :].to(volume.dtype),
        mode='bilinear',
        padding_mode='zeros',
        align_corners=False,
    )
    return out[:, :, :, 0, 0].transpose(1, 2)


class PositionalEncoding(nn.Module):
    """[x, sin(f_k x), cos(f_k x)] with f_k = factor * 2^k, k < n: 3 + 6n values for 3D input."""

    def __init__(self, n_freqs: int = 6, factor: float = 1.5):
        super().__init__()
        self.register_buffer(
            'freqs', factor * 2.0 ** torch.arange(n_freqs, dtype=torch.float32), persistent=False
        )
        self.out_dim = 3 + 6 * n_freqs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xf = x[..., None] * self.freqs.to(x.dtype)  # [..., 3, n]
        return torch.cat([x, torch.sin(xf).flatten(-2), torch.cos(xf).flatten(-2)], dim=-1)


class ResnetBlockFC(nn.Module):
    """x + fc1(relu(fc0(relu(x)))) (pixelNeRF)."""

    def __init__(self, dim: int):
        super().__init__()
        self.fc0 = nn.Linear(dim, dim)
        self.fc1 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc1(F.relu(self.fc0(F.relu(x))))


class NeuralFeatureField(nn.Module):
    """(volume feature, PE(point), view dir) -> (rgb [.., 3], sigma [..], feature [.., F])."""

    def __init__(self, cfg: FieldConfig, volume_channels: int, bounds: Sequence[float]):
        super().__init__()
        self.cfg = cfg
        self.bounds = [float(v) for v in bounds]
        self.pe = PositionalEncoding(cfg.pe_freqs, cfg.pe_freq_factor)
        self.in_dim = volume_channels + self.pe.out_dim + 3
        self.lin_in = nn.Linear(self.in_dim, cfg.hidden)
        self.blocks = nn.ModuleList([ResnetBlockFC(cfg.hidden) for _ in range(cfg.blocks)])
        self.lin_out = nn.Linear(cfg.hidden, 4 + cfg.feature_dim)

    def forward(
        self, volume: torch.Tensor, points: torch.Tensor, dirs: torch.Tensor
    ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Map volume [B, C, X, Y, Z], points and unit dirs [B, N, 3] to rgb, sigma and features.

        Returns rgb [B, N, 3], sigma [B, N], feat [B, N, F].
        """
        outs = []
        chunk = max(1, self.cfg.chunk_points // max(1, points.shape[0]))
        for s in range(0, points.shape[1], chunk):
            p, d = points[:, s : s + chunk], dirs[:, s : s + chunk]
            feat = sample_volume(volume, p, self.bounds)
            x = torch.cat(
                [feat, self.pe(normalize_points(p, self.bounds)).to(feat.dtype), d.to(feat.dtype)],
                -1,
            )
            h = self.lin_in(x)
            for blk in self.blocks:
                h = blk(h)
            outs.append(self.lin_out(F.relu(h)))
        out = torch.cat(outs, 1)
        return torch.sigmoid(out[..., :3]), F.relu(out[..., 3]), out[..., 4:]


def camera_rays(
    K: torch.Tensor, T_base_optical: torch.Tensor, pixels: torch.Tensor
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Return rays through pixel coordinates (u, v) [..., N, 2], OpenCV/CameraInfo convention.

    The centre of pixel column u is at u, as in depth back-projection.

    K [..., 3, 3], T [..., 4, 4] (link_base <- optical). Returns origins [..., N, 3] and directions
    [..., N, 3] in link_base scaled so that moving t along them advances t metres of optical z.
    """
    fx, fy = K[..., 0, 0, None], K[..., 1, 1, None]
    cx, cy = K[..., 0, 2, None], K[..., 1, 2, None]
    d_cam = torch.stack(
        [(pixels[..., 0] - cx) / fx, (pixels[..., 1] - cy) / fy, torch.ones_like(pixels[..., 0])],
        dim=-1,
    )
    rot = T_base_optical[..., :3, :3]
    dirs = d_cam @ rot.transpose(-1, -2)
    origins = T_base_optical[..., None, :3, 3].expand_as(dirs)
    return origins, dirs


@dataclass
class RenderResult:
    """Composite the values per ray.

    Returns rgb [B,R,3], depth [B,R] (optical z, m), acc [B,R], feat [B,R,F].
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    acc: torch.Tensor
    feat: torch.Tensor
    weights: torch.Tensor
    t: torch.Tensor


def composite(
    rgb: torch.Tensor,
    sigma: torch.Tensor,
    feat: torch.Tensor,
    t: torch.Tensor,
    dir_norm: torch.Tensor,
) -> RenderResult:
    """Alpha compositing along sorted samples t [B,R,S]; alpha = 1 - exp(-sigma * delta_metric)."""
    delta = (
        torch.cat([t[..., 1:] - t[..., :-1], torch.full_like(t[..., :1], 1e10)], -1)
        * dir_norm[..., None]
    )
    alpha = 1.0 - torch.exp(-sigma * delta)
    trans = torch.cumprod(
        torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha + 1e-10], -1), -1
    )[..., :-1]
    w = alpha * trans
    return RenderResult(
        rgb=(w[..., None] * rgb).sum(-2),
        depth=(w * t).sum(-1),
        acc=w.sum(-1),
        feat=(w[..., None] * feat).sum(-2),
        weights=w,
        t=t,
    )


def _uniform_samples(
    shape: Tuple[int, ...],
    n: int,
    near: float,
    far: float,
    stratified: bool,
    device: torch.device,
    dtype: torch.dtype,
) -> torch.Tensor:
    base = torch.arange(n, device=device, dtype=dtype)
    u = (
        torch.rand(shape + (n,), device=device, dtype=dtype)
        if stratified
        else torch.full(shape + (n,), 0.5, device=device, dtype=dtype)
    )
    return near + (far - near) * (base + u) / n


def render_rays(
    field_fn: FieldFn,
    origins: torch.Tensor,
    dirs: torch.Tensor,
    cfg: FieldConfig,
    depth_hint: Optional[torch.Tensor] = None,
    stratified: bool = True,
    n_coarse: Optional[int] = None,
) -> Dict[str, RenderResult]:
    """Coarse pass of n_coarse uniform samples, fine pass adding depth-guided + uniform samples.

    field_fn(points [B,N,3], unit dirs [B,N,3]) -> (rgb, sigma, feat). depth_hint [B,R] is the
    measured depth (0 = none): the depth-guided samples are N(depth, depth_std), or around the
    coarse expected depth where there is none. The fine pass evaluates all samples, sorted.
    """
    b, r, _ = origins.shape
    dev, dt = origins.device, origins.dtype
    dir_norm = dirs.norm(dim=-1)
    unit = dirs / dir_norm[..., None]

    def run(t: torch.Tensor) -> RenderResult:
        s = t.shape[-1]
        pts = origins[:, :, None, :] + dirs[:, :, None, :] * t[..., None]
        rgb, sigma, feat = field_fn(
            pts.reshape(b, r * s, 3), unit[:, :, None, :].expand(b, r, s, 3).reshape(b, -1, 3)
        )
        return composite(
            rgb.view(b, r, s, 3), sigma.view(b, r, s), feat.view(b, r, s, -1), t, dir_norm
        )

    nc = cfg.n_coarse if n_coarse is None else n_coarse
    t_c = _uniform_samples((b, r), nc, cfg.near, cfg.far, stratified, dev, dt)
    coarse = run(t_c)
    result = {'coarse': coarse}
    if cfg.n_fine_depth + cfg.n_fine_uniform > 0:
        with torch.no_grad():
            expected = (coarse.depth / coarse.acc.clamp_min(1e-6)).clamp(cfg.near, cfg.far)
            centre = (
                expected
                if depth_hint is None
                else torch.where(depth_hint > 0, depth_hint, expected)
            )
            t_d = centre[..., None] + cfg.depth_std * torch.randn(
                b, r, cfg.n_fine_depth, device=dev, dtype=dt
            )
            t_u = _uniform_samples(
                (b, r), cfg.n_fine_uniform, cfg.near, cfg.far, stratified, dev, dt
            )
            t_f = torch.sort(torch.cat([t_c, t_d.clamp(cfg.near, cfg.far), t_u], -1), -1).values
        result['fine'] = run(t_f)
    return result


def field_losses(
    renders: Dict[str, RenderResult], rgb_target: torch.Tensor, feat_target: Optional[torch.Tensor]
) -> Dict[str, torch.Tensor]:
    """RGB MSE (targets in [0, 1]) and feature MSE summed over the coarse and fine passes."""
    rgb = sum(F.mse_loss(res.rgb.float(), rgb_target.float()) for res in renders.values())
    out = {'rgb': rgb}
    if feat_target is not None:
        out['feat'] = sum(
            F.mse_loss(res.feat.float(), feat_target.float()) for res in renders.values()
        )
    return out
