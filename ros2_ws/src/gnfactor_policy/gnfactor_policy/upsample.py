"""Trilinear upsampling followed by a 'same' Conv3d, computed exactly in polyphase form.

The translation head of PerAct/GNFactor upsamples a [B, C, 20, 20, 20] volume x5 (trilinear,
align_corners=False) and convolves it with a k=5 kernel at 100^3: about 4 TFLOP for C = 128, the
costliest part of the policy. Both steps are linear, so with U the upsampling:

  conv(zero_pad(U x)) = conv(U_ext x_rep) - conv(e),   e = U_ext x_rep - zero_pad(U x)

where x_rep is x replicate-padded (which reproduces PyTorch's clamping at the borders exactly) and
U_ext the unclamped interpolation of it. The first term is translation invariant: for every output
phase r = p mod s it is a 3^3 convolution of the *low-resolution* input with a combined kernel
K_r = sum_d C[r, d, o] W_d, i.e. one conv at 20^3 with C*s^3 output channels (4.7x fewer FLOPs for
s = k = 5). e lives only in the k//2-cell band outside the volume, where it is constant along the
face normal, so the second term is a few 2D convolutions per face (about 5% of the work).
The result equals the direct computation to rounding (tested against :meth:`forward_reference`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Tuple

import torch
import torch.nn.functional as F
from torch import nn


@lru_cache(maxsize=16)
def interior_coefficients(scale: int, kernel: int) -> Tuple[torch.Tensor, int]:
    """C[r, d, o] (float64 [scale, kernel, taps]) and o_min of unclamped linear interpolation.

    Output p = scale*b + r of conv(U_ext x) receives sum_{d, o} C[r, d, o] W_d x[b + o_min + o].
    """
    half = kernel // 2
    entries = {}
    for r in range(scale):
        for d in range(kernel):
            q = r + d - half  # high-res position relative to scale*b
            src = (q + 0.5) / scale - 0.5  # PyTorch's align_corners=False source coordinate
            i0 = math.floor(src)
            lam = src - i0
            entries[(r, d, i0)] = entries.get((r, d, i0), 0.0) + (1.0 - lam)
            entries[(r, d, i0 + 1)] = entries.get((r, d, i0 + 1), 0.0) + lam
    o_min = min(o for _, _, o in entries)
    o_max = max(o for _, _, o in entries)
    c = torch.zeros(scale, kernel, o_max - o_min + 1, dtype=torch.float64)
    for (r, d, o), v in entries.items():
        c[r, d, o - o_min] += v
    return c, o_min


def combined_kernel(weight: torch.Tensor, coeff: torch.Tensor) -> torch.Tensor:
    """Conv weight [O, I, k, k, k], coefficients [s, k, t] -> polyphase kernel [O*s^3, I, t, t, t].

    Output channel (o, rx, ry, rz) computes phase (rx, ry, rz) of output channel o. Three small
    matrix products, one per axis (the kernel is separable in the interpolation, not in W).
    """
    o_ch, i_ch, k = weight.shape[:3]
    s, _, t = coeff.shape
    m = coeff.permute(1, 0, 2).reshape(k, s * t).to(weight.dtype)  # d -> (r, o)
    a = weight.reshape(-1, k) @ m  # O I dx dy (rz oz)
    a = a.view(o_ch, i_ch, k, k, s * t).transpose(3, 4).reshape(-1, k) @ m  # O I dx (rz oz) (ry oy)
    a = (
        a.view(o_ch, i_ch, k, s * t, s * t).permute(0, 1, 3, 4, 2).reshape(-1, k) @ m
    )  # O I z y (rx ox)
    a = a.view(o_ch, i_ch, s, t, s, t, s, t)  # O I rz oz ry oy rx ox
    return a.permute(0, 6, 4, 2, 1, 7, 5, 3).reshape(o_ch * s**3, i_ch, t, t, t)


class UpsampleConv3d(nn.Module):
    """y = conv3d(trilinear_upsample(x, scale), W, b, padding=k//2), exact fast form by default."""

    def __init__(
        self, in_channels: int, out_channels: int, kernel: int, scale: int, fast: bool = True
    ):
        super().__init__()
        if kernel % 2 != 1:
            raise ValueError('UpsampleConv3d needs an odd kernel')
        self.scale, self.kernel, self.fast = scale, kernel, fast
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel, kernel, kernel))
        self.bias = nn.Parameter(torch.empty(out_channels))
        # Same initialisation as nn.Conv3d.
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        bound = 1.0 / math.sqrt(in_channels * kernel**3)
        nn.init.uniform_(self.bias, -bound, bound)
        self._kernel_cache: tuple = ()

    def forward_reference(self, x: torch.Tensor) -> torch.Tensor:
        """Compute the output the direct way (upsample to the full grid, then convolve)."""
        up = F.interpolate(x, scale_factor=self.scale, mode='trilinear', align_corners=False)
        return F.conv3d(
            up, self.weight.to(up.dtype), self.bias.to(up.dtype), padding=self.kernel // 2
        )

    def _poly_kernel(self, w: torch.Tensor, coeff: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and w.requires_grad:
            return combined_kernel(w, coeff)
        # Inference: reuse the kernel while the weights are unchanged (the version counter moves
        # on every in-place update, e.g. an optimiser step or load_state_dict).
        key = (self.weight._version, self.weight.data_ptr(), w.dtype, w.device)
        if not self._kernel_cache or self._kernel_cache[0] != key:
            self._kernel_cache = (key, combined_kernel(w, coeff))
        return self._kernel_cache[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, I, n1, n2, n3] -> [B, O, s*n1, s*n2, s*n3]."""
        if not self.fast or self.scale == 1:
            return self.forward_reference(x)
        s, k = self.scale, self.kernel
        bsz, _, n1, n2, n3 = x.shape
        w = self.weight.to(x.dtype)
        coeff, o_min = interior_coefficients(s, k)
        taps = coeff.shape[-1]
        pad = max(-o_min, o_min + taps - 1)
        x_rep = F.pad(x, (pad,) * 6, mode='replicate')
        lo = pad + o_min  # first padded index read by low cell 0
        x_rep_c = x_rep[
            :, :, lo : lo + n1 + taps - 1, lo : lo + n2 + taps - 1, lo : lo + n3 + taps - 1
        ]
        out = F.conv3d(x_rep_c, self._poly_kernel(w, coeff.to(x.device)))
        o_ch = w.shape[0]
        # Pixel shuffle: (o, rx, ry, rz, bx, by, bz) -> (o, s*bx + rx, s*by + ry, s*bz + rz);
        # one copy.
        y = (
            out.view(bsz, o_ch, s, s, s, n1, n2, n3)
            .permute(0, 1, 5, 2, 6, 3, 7, 4)
            .reshape(bsz, o_ch, n1 * s, n2 * s, n3 * s)
        )
        del out
        self._subtract_face_corrections(y, x, w)
        return y.add_(self.bias.to(x.dtype).view(1, -1, 1, 1, 1))

    def _subtract_face_corrections(self, y: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> None:
        """Subtract conv(e) from y; e is the extended interpolation in the band outside each face.

        The band is partitioned between faces (x faces take every y, z; y faces take x inside the
        volume; z faces take x and y inside), so edges and corners are counted once.
        """
        s, k = self.scale, self.kernel
        half = k // 2
        sizes = x.shape[2:]
        big = [n * s for n in sizes]
        p_face = half // s + 1  # replicate padding that covers the band's interpolation taps
        for axis in range(3):
            others = [a for a in range(3) if a != axis]
            for side in (0, 1):
                face = x.select(2 + axis, 0 if side == 0 else sizes[axis] - 1)  # [B, I, m1, m2]
                face = F.pad(face, (p_face,) * 4, mode='replicate')
                up = F.interpolate(face, scale_factor=s, mode='bilinear', align_corners=False)
                off = s * p_face
                crops = []
                for a in others:
                    if a < axis:  # this part of the band belongs to an earlier axis' faces
                        crops.append((off, off + big[a], half))
                    else:
                        crops.append((off - half, off + big[a] + half, 0))
                e = up[:, :, crops[0][0] : crops[0][1], crops[1][0] : crops[1][1]]
                if crops[0][2] or crops[1][2]:
                    e = F.pad(e, (crops[1][2], crops[1][2], crops[0][2], crops[0][2]))
                for p in range(half):
                    # Output p cells inside the face sees the band through taps d < half - p.
                    wn = w.movedim(
                        2 + axis, 2
                    )  # [O, I, k(normal), k, k] with the other axes in order
                    taps = wn[:, :, : half - p] if side == 0 else wn[:, :, k - (half - p) :]
                    corr = F.conv2d(e, taps.sum(2))  # [B, O, big_a, big_b]
                    idx = p if side == 0 else big[axis] - 1 - p
                    y.select(2 + axis, idx).sub_(corr)
