"""2D teacher features for the neural feature field (pluggable; training only).

The default teacher follows GNFactor/ODISE: the Stable Diffusion v1.x VAE, image -> latent ->
decoder, and the output of the decoder's first up block (512 channels at 1/4 of the input size;
128 x 128 for a 512 x 512 input) taken as a per-pixel feature, resized to the target view. It is
loaded from a *local* diffusers model directory (``<dir>/vae`` or a bare AutoencoderKL directory).
Features are computed once per image and cached on disk by image hash. With `teacher.kind: none`
the feature loss is off (logged once); it is never replaced by random targets. A configured
teacher that cannot be loaded stops training (TeacherError): asked-for distillation never
silently turns into none.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from typing import Optional, Protocol

import numpy as np
import torch
import torch.nn.functional as F

from .config import TeacherConfig

log = logging.getLogger(__name__)


class Teacher(Protocol):
    """Per-pixel features of an RGB image."""

    name: str
    channels: int

    def features(self, rgb: np.ndarray) -> np.ndarray:
        """Map rgb uint8 [H, W, 3] to float16 [channels, H, W] (pixel-aligned with the input)."""


class StableDiffusionVAETeacher:
    """SD VAE decoder features (GNFactor's teacher), from a local directory."""

    def __init__(self, path: str, image_size: int = 512, device: str = 'cpu'):
        os.environ.setdefault('HF_HUB_OFFLINE', '1')
        p = Path(path).expanduser()
        vae_dir = p / 'vae' if (p / 'vae').is_dir() else p
        if not (vae_dir / 'config.json').is_file():
            raise FileNotFoundError(f'teacher.path: no AutoencoderKL config.json in {vae_dir}')
        try:
            from diffusers import AutoencoderKL
        except ImportError as exc:
            raise ImportError('teacher.kind sd_vae needs the pip package diffusers') from exc
        self.vae = (
            AutoencoderKL.from_pretrained(str(vae_dir), local_files_only=True).to(device).eval()
        )
        self.device = device
        self.image_size = image_size
        self.channels = int(self.vae.config.block_out_channels[-1])
        self.name = f'sd_vae:{vae_dir.resolve()}:{image_size}'
        self._captured: Optional[torch.Tensor] = None
        self.vae.decoder.up_blocks[0].register_forward_hook(self._hook)

    def _hook(self, _module, _inp, out) -> None:
        self._captured = out

    @torch.no_grad()
    def features(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        x = (
            torch.from_numpy(np.ascontiguousarray(rgb))
            .permute(2, 0, 1)[None]
            .float()
            .to(self.device)
            / 127.5
            - 1.0
        )
        x = F.interpolate(
            x, size=(self.image_size, self.image_size), mode='bilinear', align_corners=False
        )
        latent = self.vae.encode(x).latent_dist.mean
        self.vae.decode(latent)
        feat = F.interpolate(
            self._captured.float(), size=(h, w), mode='bilinear', align_corners=False
        )
        return feat[0].cpu().numpy().astype(np.float16)


class CachedTeacher:
    """Computes a teacher's features once per image; cached as .npy files named by image hash."""

    def __init__(self, teacher: Teacher, cache_dir: str = ''):
        self.teacher = teacher
        self.name, self.channels = teacher.name, teacher.channels
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._mem: dict = {}
        if self.cache_dir:
            self.cache_dir.mkdir(parents=True, exist_ok=True)

    def key(self, rgb: np.ndarray) -> str:
        h = hashlib.sha256(self.teacher.name.encode())
        h.update(str(rgb.shape).encode())
        h.update(np.ascontiguousarray(rgb).tobytes())
        return h.hexdigest()

    def features(self, rgb: np.ndarray) -> np.ndarray:
        k = self.key(rgb)
        if k in self._mem:
            return self._mem[k]
        path = self.cache_dir / f'{k}.npy' if self.cache_dir else None
        if path is not None and path.is_file():
            feat = np.load(path)
        else:
            feat = self.teacher.features(rgb)
            if path is not None:
                tmp = path.with_suffix('.tmp.npy')
                np.save(tmp, feat)
                os.replace(tmp, path)
        if len(self._mem) < 256:
            self._mem[k] = feat
        return feat


class TeacherError(RuntimeError):
    """The configured teacher cannot be built; the message names the setting and the cause."""


def build_teacher(cfg: TeacherConfig, device: str = 'cpu') -> Optional[CachedTeacher]:
    """Build the configured teacher; None for `kind: none` (feature loss off, logged).

    Raises TeacherError when `kind: sd_vae` cannot be loaded (no such directory, no
    AutoencoderKL config, unreadable weights, diffusers missing).
    """
    if cfg.kind == 'none':
        log.warning('no teacher configured (teacher.kind: none): the feature loss is switched off')
        return None
    if cfg.kind == 'sd_vae':
        try:
            teacher = StableDiffusionVAETeacher(cfg.path, cfg.image_size, device)
        except (FileNotFoundError, ImportError, OSError, ValueError) as exc:
            raise TeacherError(
                f'teacher.kind sd_vae with teacher.path {cfg.path!r}: cannot load the teacher '
                f'({exc}); give a local diffusers Stable Diffusion (or AutoencoderKL) directory, '
                f'or set teacher.kind: none to train without the feature loss'
            ) from None
        return CachedTeacher(teacher, cfg.cache_dir)
    raise ValueError(f'teacher.kind: unknown teacher {cfg.kind!r}')
