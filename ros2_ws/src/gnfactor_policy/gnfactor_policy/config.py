"""Typed configuration of the GNFactor model, its field, data and training.

Every size of the model comes from one :class:`GNFactorConfig` loaded from a YAML file
(``config/tiny.yaml``, ``config/full.yaml``). A checkpoint stores the same structure next to its
weights, so the scene bounds (metres, ``link_base``), grid size, episode length and language
encoder a model was trained with travel with it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from dataclasses import field as _dc_field
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml


@dataclass
class ModelConfig:
    """Voxel encoder + Perceiver IO policy sizes (paper defaults in ``full``)."""

    grid_size: int = 100
    # [xmin, ymin, zmin, xmax, ymax, zmax] in metres, link_base.
    scene_bounds: list = _dc_field(default_factory=lambda: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0])
    in_channels: int = 10
    # UNet stage widths: conv0, conv1/2, conv3/4, conv5/6.
    unet_channels: list = _dc_field(default_factory=lambda: [8, 16, 32, 64])
    volume_channels: int = 128
    patch_size: int = 5
    patch_channels: int = 128
    proprio_dim: int = 4
    proprio_channels: int = 128
    lang_tokens: int = 77
    # Width of each token the perceiver sees (= patch_channels + proprio_channels).
    token_dim: int = 256
    num_latents: int = 2048
    latent_dim: int = 512
    cross_heads: int = 1
    cross_dim_head: int = 64
    self_layers: int = 6
    self_heads: int = 8
    self_dim_head: int = 64
    decoder_heads: int = 1
    decoder_dim_head: int = 64
    ff_mult: int = 4
    attn_dropout: float = 0.1
    # Translation head: conv(patch grid) -> trilinear x patch_size -> conv(grid) at this width.
    up_channels: int = 128
    up_kernel: int = 5
    final_channels: int = 128
    head_hidden: list = _dc_field(default_factory=lambda: [256, 128])
    rotation_resolution_deg: float = 5.0
    spatial_softmax_temperature: float = 0.01
    # Exact polyphase form of upsample+conv (same function, ~s^3/(k/s+1)^3 fewer FLOPs).
    fast_upsample: bool = True
    # Not in the paper: the proprio vector, with a sin/cos encoding, also goes straight to the
    # action heads (concatenated to the MLP's pooled features, and a zero-initialised FiLM scale
    # (1 + tanh) and shift per channel of the perceiver's output before the translation decoder).
    # In a short CPU run the paper's only path, proprio tiled onto the perceiver's input tokens,
    # was learned away, so the policy could not tell which keyframe came next (docs/model.md).
    proprio_skip: bool = False
    # With proprio_skip: the FiLM of the perceiver's output (False: only the concatenation into
    # the MLP head, the FiLM-less arm that measures what the FiLM adds; docs/model.md).
    proprio_film: bool = True
    # Not in the paper: the instruction's sentence vector (the mean of its non-padding token
    # features, MiniLM's own pooling) is added, through a zero-initialised linear layer, to every
    # latent before the cross-attention. With one cross-attention head the 77 word tokens compete
    # with the voxel tokens in one softmax; in the push_buttons runs they lost (a median 1e-10 of
    # the attention), and the policy ignored its instruction. This gives the queries the
    # instruction directly; tried once on push_buttons it was learned away by step 3000
    # (docs/model.md). Off: the paper's only route, the word tokens.
    lang_latents: bool = False
    # Not in the paper: a FiLM (scale 1 + tanh, shift per channel; zero-initialised) of the voxel
    # encoder's output volume by the sentence vector, before the policy reads it (patchify,
    # pooling, the translation decoder's skip), so a colour word can gate the channels that
    # respond to its colour in every voxel. Tried once on push_buttons it moved the logits but not
    # the chosen button, and lost 13 points (docs/model.md). The field renders the unmodulated
    # volume.
    lang_film: bool = False
    # Not in the paper: a language-voxel match added to the encoder's output volume. Each voxel
    # of the observation (its colour, occupancy, place) gets a small code (a 1x1x1 conv, 16
    # channels); the sentence vector, through a zero-initialised linear layer, picks a bilinear
    # read-out of that code for each of the volume's channels, so a colour word can mark the
    # voxels of its colour from the raw RGB, which lang_film could not (it gates channels the
    # encoder had already trained, which coded "a trained colour" and not which one). The field
    # renders the unmodulated volume. Trials on push_buttons: docs/model.md.
    lang_match: bool = False
    # Not in the paper: an instruction gate on the observation. Each occupied voxel's features
    # (colour, xyz, occupancy; not the index channels) are scaled by 1 + tanh(s), where s is a
    # bilinear read-out, by the sentence vector through a zero-initialised linear layer, of the
    # voxel's own 16-channel code (a 1x1x1 conv). A colour word can so dim or brighten the voxels
    # of a colour before the encoder sees them, and the policy's own button finding does the
    # rest. The field renders the ungated scene (a second encoder pass, in training only). On
    # push_buttons it made the shipped policy follow the colour word (docs/model.md).
    lang_gate: bool = False

    @property
    def rotation_bins(self) -> int:
        """Bins per Euler axis (72 for 5 degrees)."""
        return int(round(360.0 / self.rotation_resolution_deg))

    @property
    def patch_grid(self) -> int:
        """Tokens per axis after patchifying the volume."""
        return self.grid_size // self.patch_size


@dataclass
class FieldConfig:
    """Generalizable neural feature field (training only)."""

    enabled: bool = True
    hidden: int = 512
    blocks: int = 5
    feature_dim: int = 512
    pe_freqs: int = 6
    pe_freq_factor: float = 1.5
    n_coarse: int = 64
    n_fine_depth: int = 32
    n_fine_uniform: int = 32
    # Std (m) of the depth-guided fine samples around the measured (or coarse expected) depth.
    depth_std: float = 0.01
    near: float = 0.1
    far: float = 4.0
    rays_per_step: int = 512
    chunk_points: int = 65536
    lambda_recon: float = 0.01
    lambda_feat: float = 0.01


@dataclass
class LanguageConfig:
    """Instruction encoder: token features [tokens, width] fed to the policy."""

    # 'minilm' (embedded offline default), 'clip' (local weights directory) or 'hash' (tests).
    encoder: str = 'minilm'
    path: str = ''
    tokens: int = 77
    width: int = 384


@dataclass
class TeacherConfig:
    """2D teacher features for the field (Stable Diffusion VAE decoder features)."""

    # 'none' switches the feature loss off; 'sd_vae' loads a local diffusers model directory.
    kind: str = 'none'
    path: str = ''
    image_size: int = 512
    cache_dir: str = ''


@dataclass
class DataConfig:
    """Samples, keyframes and augmentation."""

    # Episode length L of the time feature (1 - k/(L-1))*2 - 1, used in training and acting.
    episode_length: int = 25
    target_size: list = _dc_field(default_factory=lambda: [128, 128])  # [width, height]
    demo_augmentation_every: int = 10
    # The neural field's target views: `observation` (the paper's and the official code's): the
    # views of the moment the sample's voxels were made from (the ring views recorded with that
    # camera frame, else its input views); `keyframe`: the views recorded at the sample's target
    # keyframe, i.e. the future (how the checkpoints shipped before 2026-12-21 were trained).
    field_views: str = 'observation'
    se3_translation_fraction: float = 0.125
    se3_yaw_deg: float = 45.0
    se3_yaw_step_deg: float = 5.0
    se3_retries: int = 10
    keyframe_velocity_threshold: float = 0.1
    keyframe_cooldown: int = 4
    gripper_open_threshold: float = 0.425
    finger_range: list = _dc_field(default_factory=lambda: [0.0, 0.85])


#: train.sampling's values (TrainConfig.sampling says what each does).
SAMPLINGS = ('task_uniform', 'uniform', 'keyframe_balanced')


@dataclass
class TrainConfig:
    """Optimiser and loop (paper Table 9)."""

    lr: float = 5e-4
    # constant (the paper) or cosine: linear warm-up over warmup_steps, then cosine decay to
    # lr_min_fraction * lr at `iterations` (lets a short CPU run use a larger lr and still settle).
    lr_schedule: str = 'constant'
    warmup_steps: int = 0
    lr_min_fraction: float = 0.0
    weight_decay: float = 1e-6
    betas: list = _dc_field(default_factory=lambda: [0.9, 0.999])
    eps: float = 1e-6
    trust_clip: float = 10.0
    batch_size: int = 2
    iterations: int = 100000
    checkpoint_every: int = 10000
    log_every: int = 100
    image_every: int = 1000
    seed: int = 0
    bf16: bool = True
    num_workers: int = 2
    augment: bool = True
    # Policy convolutions on channels-last volumes: 1.5-1.8x faster training steps on the CPU
    # (oneDNN), the preferred cuDNN layout for bf16 as well.
    channels_last: bool = True
    # How batches draw the cached samples (with replacement). task_uniform: each task equally
    # often (or by task_weights), the samples of a task alike: the official code's
    # TaskUniformReplayBuffer, and for one task the very draws of uniform. uniform: every
    # sample alike, so a task's share is its share of the samples (in the 10-task run 3.7 %
    # for turn_tap's 2-3 keyframes, 30 % for stack_blocks' 20). keyframe_balanced: each
    # keyframe number equally often (weight 1 / count of the sample's keyframe number); the
    # first keyframe has one or two observations per demonstration (2 % of sim50's samples)
    # and was the one sim50 never fitted (docs/model.md). The bundled configs set task_uniform;
    # the default stays uniform, what a saved config without the key (older) was trained with.
    sampling: str = 'uniform'
    # task_uniform: a task's relative weight (1 for every task not named), e.g.
    # {push_buttons: 9} with 9 other tasks: push_buttons gets half the batches.
    task_weights: dict = _dc_field(default_factory=dict)
    # Parameter name prefixes (e.g. policy.lang_gate): when given, only these train and every
    # other weight keeps its initial value (train --init): a new route fitted onto a trained
    # policy without moving what it already does. Empty: everything trains.
    train_only: list = _dc_field(default_factory=list)


@dataclass
class GNFactorConfig:
    """The whole configuration (one YAML file)."""

    name: str = 'full'
    model: ModelConfig = _dc_field(default_factory=ModelConfig)
    field: FieldConfig = _dc_field(default_factory=FieldConfig)
    language: LanguageConfig = _dc_field(default_factory=LanguageConfig)
    teacher: TeacherConfig = _dc_field(default_factory=TeacherConfig)
    data: DataConfig = _dc_field(default_factory=DataConfig)
    train: TrainConfig = _dc_field(default_factory=TrainConfig)

    def validate(self) -> None:
        """Raise ValueError naming the first inconsistent setting."""
        m = self.model
        if len(m.scene_bounds) != 6:
            raise ValueError(f'model.scene_bounds needs 6 values, got {m.scene_bounds}')
        lo, hi = m.scene_bounds[:3], m.scene_bounds[3:]
        if any(b <= a for a, b in zip(lo, hi)):
            raise ValueError(f'model.scene_bounds max must exceed min: {m.scene_bounds}')
        if m.grid_size % m.patch_size:
            raise ValueError(
                f'model.grid_size {m.grid_size} is not a multiple of patch_size {m.patch_size}'
            )
        if m.token_dim != m.patch_channels + m.proprio_channels:
            raise ValueError('model.token_dim must equal patch_channels + proprio_channels')
        if len(m.unet_channels) != 4:
            raise ValueError('model.unet_channels needs 4 widths')
        if abs(360.0 / m.rotation_resolution_deg - m.rotation_bins) > 1e-9:
            raise ValueError('model.rotation_resolution_deg must divide 360')
        if m.up_kernel % 2 != 1:
            raise ValueError('model.up_kernel must be odd')
        if self.data.episode_length < 2:
            raise ValueError('data.episode_length must be >= 2')
        if self.data.field_views not in ('observation', 'keyframe'):
            raise ValueError(
                f'data.field_views must be observation or keyframe, got {self.data.field_views!r}'
            )
        if self.language.encoder not in ('minilm', 'clip', 'hash'):
            raise ValueError(
                f'language.encoder must be minilm, clip or hash, got {self.language.encoder!r}'
            )
        if self.train.sampling not in SAMPLINGS:
            raise ValueError(
                f'train.sampling must be one of {", ".join(SAMPLINGS)}, got {self.train.sampling!r}'
            )
        weights = self.train.task_weights
        if not isinstance(weights, dict):
            raise ValueError(f'train.task_weights must be a mapping task: weight, got {weights!r}')
        bad = {
            t: w
            for t, w in weights.items()
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not w > 0
        }
        if bad:
            raise ValueError(f'train.task_weights must be numbers > 0, got {bad}')
        if weights and self.train.sampling != 'task_uniform':
            raise ValueError(
                f'train.task_weights {weights} need train.sampling task_uniform, '
                f'not {self.train.sampling!r}'
            )
        if self.train.lr_schedule not in ('constant', 'cosine'):
            raise ValueError(
                f'train.lr_schedule must be constant or cosine, got {self.train.lr_schedule!r}'
            )
        if self.train.warmup_steps < 0 or not 0.0 <= self.train.lr_min_fraction <= 1.0:
            raise ValueError('train.warmup_steps must be >= 0 and train.lr_min_fraction in [0, 1]')
        if self.teacher.kind not in ('none', 'sd_vae'):
            raise ValueError(f'teacher.kind must be none or sd_vae, got {self.teacher.kind!r}')

    def to_dict(self) -> dict:
        """Plain nested dict (YAML/JSON serialisable)."""
        return dataclasses.asdict(self)

    def to_yaml(self, path: Union[str, Path, None] = None) -> str:
        """Serialise to YAML text; write it to ``path`` when given."""
        text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_dict(cls, data: dict) -> 'GNFactorConfig':
        """Build from a nested dict; unknown keys or wrong types raise ValueError."""
        cfg = _from_dict(cls, data, 'config')
        cfg.validate()
        return cfg

    @classmethod
    def from_yaml(cls, path: Union[str, Path]) -> 'GNFactorConfig':
        """Load a YAML file (a path, or a bundled config name like 'tiny')."""
        p = resolve_config_path(path)
        data = yaml.safe_load(p.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f'{p}: the top level must be a mapping')
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f'{p}: {exc}') from None


def resolve_config_path(path: Union[str, Path]) -> Path:
    """Resolve a file path, or the name of a config shipped with the package (tiny, full)."""
    p = Path(path)
    if p.is_file():
        return p
    for base in _bundled_config_dirs():
        cand = base / f'{path}.yaml'
        if cand.is_file():
            return cand
    raise FileNotFoundError(f'config {path!s}: no such file and no bundled config of that name')


def _bundled_config_dirs() -> list:
    here = Path(__file__).resolve().parent
    dirs = [here.parent / 'config']  # source tree
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory('gnfactor_policy')) / 'config')
    except Exception:  # not in a sourced ROS workspace: the share dir by prefix guess
        pass
    # Installed layout: <prefix>/lib/pythonX/site-packages/gnfactor_policy -> <prefix>/share/...
    for parent in here.parents:
        cand = parent / 'share' / 'gnfactor_policy' / 'config'
        if cand.is_dir():
            dirs.append(cand)
            break
    return dirs


def _from_dict(cls: Any, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f'{where}: expected a mapping, got {type(data).__name__}')
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    extra = set(data) - names
    if extra:
        raise ValueError(f'{where}: unknown keys {sorted(extra)}')
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        kwargs[f.name] = _convert(hints[f.name], data[f.name], f'{where}.{f.name}')
    return cls(**kwargs)


def _convert(tp: Any, value: Any, where: str) -> Any:
    if dataclasses.is_dataclass(tp):
        return _from_dict(tp, value, where)
    origin = get_origin(tp)
    if origin is Union:  # Optional[X]
        if value is None:
            return None
        args = [a for a in get_args(tp) if a is not type(None)]
        return _convert(args[0], value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f'{where}: expected true/false, got {value!r}')
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f'{where}: expected an integer, got {value!r}')
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{where}: expected a number, got {value!r}')
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f'{where}: expected a string, got {value!r}')
        return value
    if tp is list or origin is list:
        if not isinstance(value, list):
            raise ValueError(f'{where}: expected a list, got {value!r}')
        return list(value)
    return value


__all__ = [
    'ModelConfig',
    'FieldConfig',
    'LanguageConfig',
    'TeacherConfig',
    'DataConfig',
    'TrainConfig',
    'GNFactorConfig',
    'resolve_config_path',
]
