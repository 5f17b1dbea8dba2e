"""The lightweight 3D UNet voxel encoder of GNFactor (MultiLayer3DEncoderShallow).

Input [B, in_channels, X, Y, Z] (the 10-channel observation, axis i = x), output
[B, volume_channels, X, Y, Z] at the input resolution.
"""

from __future__ import annotations

import torch
from torch import nn


class ConvBNAct(nn.Sequential):
    """Conv3d (no bias) + BatchNorm3d + LeakyReLU(0.01)."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__(
            nn.Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm3d(cout),
            nn.LeakyReLU(0.01, inplace=True),
        )


class DeconvBNAct(nn.Module):
    """ConvTranspose3d k3 s2 p1 (no bias) + BN + LeakyReLU; output size given by the skip."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.ConvTranspose3d(cin, cout, 3, stride=2, padding=1, bias=False)
        self.bn = nn.BatchNorm3d(cout)
        self.act = nn.LeakyReLU(0.01, inplace=True)

    def forward(self, x: torch.Tensor, size: torch.Size) -> torch.Tensor:
        # output_size picks the output padding, so any grid size works (100 -> 13 -> 100,
        # 20 -> 3 -> 20).
        return self.act(self.bn(self.conv(x, output_size=list(size))))


class VoxelUNet3D(nn.Module):
    """conv0 at full res; three stride-2 stages; three transposed convs with additive skips."""

    def __init__(
        self, in_channels: int = 10, channels: tuple = (8, 16, 32, 64), out_channels: int = 128
    ):
        super().__init__()
        c0, c1, c2, c3 = channels
        self.conv0 = ConvBNAct(in_channels, c0)
        self.conv1 = ConvBNAct(c0, c1, 2)
        self.conv2 = ConvBNAct(c1, c1)
        self.conv3 = ConvBNAct(c1, c2, 2)
        self.conv4 = ConvBNAct(c2, c2)
        self.conv5 = ConvBNAct(c2, c3, 2)
        self.conv6 = ConvBNAct(c3, c3)
        self.conv7 = DeconvBNAct(c3, c2)
        self.conv9 = DeconvBNAct(c2, c1)
        self.conv11 = DeconvBNAct(c1, c0)
        self.conv_out = nn.Conv3d(c0, out_channels, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, C_in, X, Y, Z] -> [B, out_channels, X, Y, Z]."""
        x0 = self.conv0(x)
        x2 = self.conv2(self.conv1(x0))
        x4 = self.conv4(self.conv3(x2))
        x6 = self.conv6(self.conv5(x4))
        u = self.conv7(x6, x4.shape[-3:]) + x4
        u = self.conv9(u, x2.shape[-3:]) + x2
        u = self.conv11(u, x0.shape[-3:]) + x0
        return self.conv_out(u)
