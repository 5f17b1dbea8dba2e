"""The GNFactor policy: 3D UNet voxel encoder + Perceiver IO + translation/rotation/gripper heads.

Inputs: voxels [B, 10, X, Y, Z] float32 (GNFactor channel order, axis i = x of link_base),
proprio [B, 4] (gripper open, two finger positions, time feature), language token features
[B, T, W]. Outputs: translation logits over every cell [B, X, Y, Z], rotation logits [B, 3, bins]
(Euler xyz), gripper-open and ignore-collisions logits [B, 2], and the encoder volume
[B, C, X, Y, Z] that the neural feature field samples during training.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .action import ActionTarget, unflatten_index
from .config import GNFactorConfig, ModelConfig
from .encoder import VoxelUNet3D
from .perceiver import PerceiverIO
from .upsample import UpsampleConv3d


class SpatialSoftmax3D(nn.Module):
    """Expected (x, y, z) in [-1, 1] of softmax(features / T) per channel -> [B, 3C].

    Chunked over channels so a 100^3 x 128 volume never gets a full-size softmax copy.
    """

    def __init__(self, temperature: float = 0.01, chunk: int = 16):
        super().__init__()
        self.temperature = temperature
        self.chunk = chunk

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, nx, ny, nz = x.shape
        dev, dt = x.device, x.dtype
        gx = torch.linspace(-1.0, 1.0, nx, device=dev, dtype=dt)
        gy = torch.linspace(-1.0, 1.0, ny, device=dev, dtype=dt)
        gz = torch.linspace(-1.0, 1.0, nz, device=dev, dtype=dt)
        outs = []
        for c0 in range(0, c, self.chunk):
            p = torch.softmax(
                x[:, c0 : c0 + self.chunk].reshape(b, -1, nx * ny * nz) / self.temperature, dim=-1
            )
            p = p.view(b, -1, nx, ny, nz)
            ex = (p.sum((3, 4)) * gx).sum(-1)
            ey = (p.sum((2, 4)) * gy).sum(-1)
            ez = (p.sum((2, 3)) * gz).sum(-1)
            outs.append(torch.stack([ex, ey, ez], dim=-1).reshape(b, -1))
        return torch.cat(outs, dim=1)


class ConcatConv3d(nn.Module):
    """Conv3d over cat([a, b], 1) computed as conv(a) + conv(b): no concatenated copy of volumes.

    Holds one weight [O, Ca + Cb, k, k, k], so it is the same function and state as nn.Conv3d.
    """

    def __init__(self, ca: int, cb: int, out: int, kernel: int):
        super().__init__()
        self.ca = ca
        self.conv = nn.Conv3d(ca + cb, out, kernel, padding=kernel // 2)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        w = self.conv.weight
        pad = self.conv.padding
        out = F.conv3d(a, w[:, : self.ca], self.conv.bias, padding=pad)
        return out + F.conv3d(b, w[:, self.ca :], None, padding=pad)


def _lrelu() -> nn.Module:
    return nn.LeakyReLU(0.02, inplace=True)


PROPRIO_FREQUENCIES = 4


# Channels of the per-voxel code that lang_match and lang_gate read (ModelConfig).
VOXEL_CODE_CHANNELS = 16
# The observation's index channels, (i, j, k) / grid_size (gnfactor_perception.voxelization):
# set in empty cells too, so lang_gate leaves them alone.
INDEX_CHANNELS = slice(6, 9)
# The opt-in instruction routes' layers: each starts as the identity (its last layer is
# zero-initialised), so weights trained without them load with them added (train --init).
INSTRUCTION_ROUTE_PREFIXES = (
    'policy.lang_latents.',
    'policy.lang_film.',
    'policy.lang_match.',
    'policy.lang_match_code.',
    'policy.lang_gate.',
    'policy.lang_gate_code.',
)


def _zero_linear(cin: int, cout: int) -> nn.Linear:
    """Return a linear layer with zero weight and bias: a route that starts switched off."""
    layer = nn.Linear(cin, cout)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def _voxel_code(in_channels: int) -> nn.Module:
    """Per-voxel code of the observation: 1x1x1 conv to VOXEL_CODE_CHANNELS + LeakyReLU."""
    return nn.Sequential(nn.Conv3d(in_channels, VOXEL_CODE_CHANNELS, 1), _lrelu())


def proprio_encoding_dim(proprio_dim: int) -> int:
    """Width of ``proprio_encoding`` for a proprio vector of ``proprio_dim`` values."""
    return proprio_dim * (1 + 2 * PROPRIO_FREQUENCIES)


def sentence_vector(lang: torch.Tensor) -> torch.Tensor:
    """[B, T, W] token features -> [B, W]: the mean over the tokens that are not all zero.

    The MiniLM encoder zeroes its padding tokens, so this is its own mean pooling; an encoder
    without zeroed padding (CLIP) gets the mean over all T tokens.
    """
    valid = (lang.abs().amax(-1, keepdim=True) > 0).to(lang.dtype)  # [B, T, 1]
    return (lang * valid).sum(1) / valid.sum(1).clamp(min=1.0)


def proprio_encoding(proprio: torch.Tensor) -> torch.Tensor:
    """[B, P] -> [B, P * 9]: the values and sin/cos(2^j pi v), j = 0..3.

    Consecutive keyframes differ by only 2/(L-1) = 0.083 in the time feature; at 8 pi that is a
    2 pi/3 phase step, so the heads can tell keyframes apart with small weights.
    """
    freqs = (
        2.0 ** torch.arange(PROPRIO_FREQUENCIES, device=proprio.device, dtype=proprio.dtype)
    ) * math.pi
    ang = proprio[..., None] * freqs  # [B, P, F]
    return torch.cat([proprio, torch.sin(ang).flatten(1), torch.cos(ang).flatten(1)], dim=1)


class GNFactorPolicy(nn.Module):
    """Voxel encoder + Perceiver IO + action heads (the part that runs at inference)."""

    def __init__(self, cfg: ModelConfig, lang_width: int):
        super().__init__()
        self.cfg = cfg
        g = cfg.patch_grid
        self.encoder = VoxelUNet3D(cfg.in_channels, tuple(cfg.unet_channels), cfg.volume_channels)
        self.patchify = nn.Sequential(
            nn.Conv3d(
                cfg.volume_channels, cfg.patch_channels, cfg.patch_size, stride=cfg.patch_size
            ),
            _lrelu(),
        )
        self.proprio = nn.Sequential(nn.Linear(cfg.proprio_dim, cfg.proprio_channels), _lrelu())
        self.lang_proj = nn.Linear(lang_width, cfg.token_dim)
        self.pos_embed = nn.Parameter(torch.randn(1, cfg.lang_tokens + g**3, cfg.token_dim) * 0.02)
        self.perceiver = PerceiverIO(
            cfg.token_dim,
            cfg.num_latents,
            cfg.latent_dim,
            cfg.cross_heads,
            cfg.cross_dim_head,
            cfg.self_layers,
            cfg.self_heads,
            cfg.self_dim_head,
            cfg.decoder_heads,
            cfg.decoder_dim_head,
            cfg.ff_mult,
            cfg.attn_dropout,
        )
        k = cfg.up_kernel
        self.up_in = nn.Sequential(
            nn.Conv3d(cfg.token_dim, cfg.up_channels, k, padding=k // 2), _lrelu()
        )
        self.up_conv = UpsampleConv3d(
            cfg.up_channels, cfg.up_channels, k, cfg.patch_size, cfg.fast_upsample
        )
        self.final = ConcatConv3d(cfg.up_channels, cfg.volume_channels, cfg.final_channels, 3)
        self.trans_out = nn.Conv3d(cfg.final_channels, 1, 3, padding=1)
        self.spatial_softmax = SpatialSoftmax3D(cfg.spatial_softmax_temperature)
        feat_dim = 4 * (cfg.volume_channels + cfg.token_dim + cfg.final_channels)
        self.proprio_skip = None
        if cfg.proprio_skip and cfg.proprio_film:
            # FiLM of the perceiver's output by the proprio (scale in (0, 2) through tanh, and
            # shift, per channel), starting as the identity.
            pe_dim = proprio_encoding_dim(cfg.proprio_dim)
            self.proprio_skip = _zero_linear(pe_dim, 2 * cfg.token_dim)
        if cfg.proprio_skip:
            feat_dim += proprio_encoding_dim(cfg.proprio_dim)
        self.lang_film = None
        if cfg.lang_film:
            # Zero-initialised (the identity) and in the plain-step group, like proprio_skip.
            self.lang_film = _zero_linear(lang_width, 2 * cfg.volume_channels)
        self.lang_latents = None
        if cfg.lang_latents:
            # Zero-initialised, so the model starts as the paper's; trained with the plain step
            # (train.PLAIN_STEP_PREFIXES), since LAMB would keep a zero weight at zero.
            self.lang_latents = _zero_linear(lang_width, cfg.latent_dim)
        self.lang_match_code = None
        self.lang_match = None
        if cfg.lang_match:
            self.lang_match_code = _voxel_code(cfg.in_channels)
            # Zero-initialised (the match starts at 0: the model without it), plain-step group.
            self.lang_match = _zero_linear(lang_width, cfg.volume_channels * VOXEL_CODE_CHANNELS)
        self.lang_gate_code = None
        self.lang_gate = None
        if cfg.lang_gate:
            self.lang_gate_code = _voxel_code(cfg.in_channels)
            # Zero-initialised (every gate 1: the model without it), plain-step group.
            self.lang_gate = _zero_linear(lang_width, VOXEL_CODE_CHANNELS)
            gated = torch.ones(cfg.in_channels)
            gated[INDEX_CHANNELS] = 0.0
            self.register_buffer('lang_gate_channels', gated.view(1, -1, 1, 1, 1), persistent=False)
        h0, h1 = cfg.head_hidden
        self.mlp = nn.Sequential(
            nn.Linear(feat_dim, h0),
            _lrelu(),
            nn.Linear(h0, h1),
            _lrelu(),
            nn.Linear(h1, 3 * cfg.rotation_bins + 4),
        )

    def _pool(self, x: torch.Tensor) -> List[torch.Tensor]:
        return [self.spatial_softmax(x), x.amax(dim=(2, 3, 4))]

    def forward(
        self,
        voxels: torch.Tensor,
        proprio: torch.Tensor,
        lang: torch.Tensor,
        scene_volume: bool = False,
    ) -> Dict[str, torch.Tensor]:
        """See the module docstring for shapes.

        'volume' in the result is the encoder's output for the observation as it is, what the
        field renders. With model.lang_gate the policy reads the volume of the gated
        observation, and 'volume' (a second encoder pass) is there only with scene_volume.
        """
        cfg = self.cfg
        b = voxels.shape[0]
        n = cfg.grid_size
        if tuple(voxels.shape[1:]) != (cfg.in_channels, n, n, n):
            raise ValueError(
                f'voxels: expected [B, {cfg.in_channels}, {n}, {n}, {n}], got {list(voxels.shape)}'
            )
        if tuple(lang.shape[1:2]) != (cfg.lang_tokens,):
            raise ValueError(f'lang: expected {cfg.lang_tokens} tokens, got {list(lang.shape)}')
        routes = cfg.lang_film or cfg.lang_latents or cfg.lang_match or cfg.lang_gate
        sentence = sentence_vector(lang) if routes else None
        field_volume = None  # the scene, whatever the instruction: what the field renders
        if self.lang_gate is not None:
            code = self.lang_gate_code(voxels)  # [B, K, X, Y, Z]
            read = self.lang_gate(sentence.to(code.dtype))  # [B, K]
            gate = torch.tanh(torch.einsum('bk,bkxyz->bxyz', read, code.to(read.dtype)))
            volume = self.encoder(voxels * (1.0 + gate[:, None] * self.lang_gate_channels))
            if scene_volume:
                field_volume = self.encoder(voxels)
        else:
            volume = field_volume = self.encoder(voxels)
        if self.lang_film is not None:
            film = self.lang_film(sentence.to(volume.dtype))[:, :, None, None, None]
            scale, shift = film.chunk(2, dim=1)
            volume = volume * (1.0 + torch.tanh(scale)) + shift
        if self.lang_match is not None:
            code = self.lang_match_code(voxels.to(volume.dtype))  # [B, K, X, Y, Z]
            read = self.lang_match(sentence.to(volume.dtype))
            read = read.view(b, cfg.volume_channels, VOXEL_CODE_CHANNELS)
            volume = volume + torch.einsum('bvk,bkxyz->bvxyz', read, code.to(read.dtype))
        feats = self._pool(volume)
        g = cfg.patch_grid
        patches = self.patchify(volume)  # [B, P, g, g, g]
        pro = self.proprio(proprio)[:, :, None, None, None].expand(-1, -1, g, g, g)
        vox_tokens = torch.cat([patches, pro], 1).flatten(2).transpose(1, 2)  # [B, g^3, token]
        tokens = torch.cat([self.lang_proj(lang), vox_tokens], 1) + self.pos_embed
        offset = self.lang_latents(sentence) if self.lang_latents is not None else None
        x = self.perceiver(tokens, offset)[:, cfg.lang_tokens :]
        x = x.transpose(1, 2).reshape(b, cfg.token_dim, g, g, g)
        pe = proprio_encoding(proprio.float()) if cfg.proprio_skip else None
        if self.proprio_skip is not None:
            scale, shift = self.proprio_skip(pe.to(x.dtype))[:, :, None, None, None].chunk(2, dim=1)
            x = x * (1.0 + torch.tanh(scale)) + shift
        feats += self._pool(x)
        u = F.leaky_relu(self.up_conv(self.up_in(x)), 0.02, inplace=True)
        u = F.leaky_relu(self.final(u, volume), 0.02, inplace=True)
        trans = self.trans_out(u)[:, 0]
        feats += self._pool(u)
        del u
        if pe is not None:
            feats.append(pe.to(feats[0].dtype))
        out = self.mlp(torch.cat(feats, 1))
        nb = cfg.rotation_bins
        return {
            'trans': trans,
            'rot': out[:, : 3 * nb].view(b, 3, nb),
            'grip': out[:, 3 * nb : 3 * nb + 2],
            'coll': out[:, 3 * nb + 2 : 3 * nb + 4],
            **({'volume': field_volume} if field_volume is not None else {}),
        }


def decode_outputs(outputs: Dict[str, torch.Tensor]) -> List[ActionTarget]:
    """Argmax of every head -> discretised targets (one per batch element)."""
    trans = outputs['trans']
    n = trans.shape[-1]
    flat = trans.flatten(1).argmax(1).cpu().numpy()
    idx = unflatten_index(flat, n)
    rot = outputs['rot'].argmax(-1).cpu().numpy()
    grip = outputs['grip'].argmax(-1).cpu().numpy()
    coll = outputs['coll'].argmax(-1).cpu().numpy()
    return [
        ActionTarget(
            trans_index=idx[i],
            rot_bins=rot[i].astype(np.int64),
            gripper_open=int(grip[i]),
            ignore_collisions=int(coll[i]),
        )
        for i in range(len(flat))
    ]


def policy_losses(
    outputs: Dict[str, torch.Tensor],
    trans_index: torch.Tensor,
    rot_bins: torch.Tensor,
    gripper_open: torch.Tensor,
    ignore_collisions: torch.Tensor,
) -> Dict[str, torch.Tensor]:
    """Cross-entropies of the four heads (weights 1, as in the paper); targets are int64 tensors."""
    trans = outputs['trans'].float()
    n = trans.shape[-1]
    flat = (trans_index[:, 0] * n + trans_index[:, 1]) * n + trans_index[:, 2]
    rot = outputs['rot'].float()
    return {
        'trans': F.cross_entropy(trans.flatten(1), flat),
        'rot': F.cross_entropy(rot.reshape(-1, rot.shape[-1]), rot_bins.reshape(-1)) * 3.0,
        'grip': F.cross_entropy(outputs['grip'].float(), gripper_open),
        'coll': F.cross_entropy(outputs['coll'].float(), ignore_collisions),
    }


class GNFactorModel(nn.Module):
    """Policy plus (for training) the neural feature field; checkpoints hold both."""

    def __init__(
        self,
        cfg: GNFactorConfig,
        lang_width: Optional[int] = None,
        with_field: Optional[bool] = None,
    ):
        super().__init__()
        from .field import NeuralFeatureField  # the field is training-only

        self.cfg = cfg
        width = cfg.language.width if lang_width is None else lang_width
        self.policy = GNFactorPolicy(cfg.model, width)
        use_field = cfg.field.enabled if with_field is None else with_field
        self.field: Optional[nn.Module] = (
            NeuralFeatureField(cfg.field, cfg.model.volume_channels, cfg.model.scene_bounds)
            if use_field
            else None
        )

    def forward(
        self, voxels: torch.Tensor, proprio: torch.Tensor, lang: torch.Tensor
    ) -> Dict[str, torch.Tensor]:
        """Run the policy forward (the field is driven by the trainer with rays)."""
        return self.policy(voxels, proprio, lang, scene_volume=self.field is not None)


def module_parameter_counts(model: nn.Module, depth: int = 2) -> Dict[str, int]:
    """Parameter count per module name, down to ``depth`` levels, plus 'total'."""
    counts: Dict[str, int] = {}
    for name, p in model.named_parameters():
        key = '.'.join(name.split('.')[:depth])
        counts[key] = counts.get(key, 0) + p.numel()
    counts['total'] = sum(p.numel() for p in model.parameters())
    return counts


__all__ = [
    'GNFactorPolicy',
    'GNFactorModel',
    'SpatialSoftmax3D',
    'sentence_vector',
    'ConcatConv3d',
    'decode_outputs',
    'policy_losses',
    'module_parameter_counts',
]
