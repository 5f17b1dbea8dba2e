"""`ros2 run gnfactor_policy train --config C --data D --out O`: train GNFactor from a sample cache.

Progress bar, TensorBoard scalars (tensorboardX) in O/tb and O/losses.jsonl, rendered RGB /
feature / depth images in O/images (PNG, also in TensorBoard), checkpoints in
O/checkpoints/step_NNNNNNN, each with its model card, and resume from the latest; bf16 autocast
on CUDA, multi-GPU DDP under torchrun, seeds.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import math
import os
import random
import shlex
import signal
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from .card import (
    INSTRUCTION_IGNORED_BELOW,
    DataSource,
    ModelCard,
    config_sha256,
    machine_description,
    read_card,
    tasks_from_episodes,
    unknowns_of,
)
from .checkpoint import (
    PathLike,
    check_scene,
    check_state_dict,
    load_optimizer_state,
    load_trainer_state,
    read_checkpoint,
    save_checkpoint,
    sha256_file,
)
from .config import GNFactorConfig, TrainConfig
from .data import Sample, SampleCache, VoxelizeFn, fill_teacher_features
from .field import camera_rays, field_losses, render_rays
from .inspect_model import instruction_sensitivity
from .language import build_language_encoder
from .model import INSTRUCTION_ROUTE_PREFIXES, GNFactorModel, policy_losses
from .optim import Lamb

log = logging.getLogger('gnfactor_policy.train')


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def perception_voxelizer(cfg: GNFactorConfig) -> VoxelizeFn:
    """Return gnfactor_perception's shared dense voxelizer for this config's bounds and grid."""
    try:
        from gnfactor_perception.voxelization import CameraFrame, VoxelGridSpec, dense_voxels
    except ImportError as exc:
        raise ImportError(
            'training needs gnfactor_perception.voxelization (build and source the workspace)'
        ) from exc
    spec = VoxelGridSpec(tuple(float(v) for v in cfg.model.scene_bounds), cfg.model.grid_size)

    def voxelize(views):
        return dense_voxels(
            [CameraFrame(v.rgb, v.depth, v.K, v.T_base_optical) for v in views], spec
        )

    return voxelize


def lr_at(step: int, tc: TrainConfig, iterations: Optional[int] = None) -> float:
    """Learning rate for optimiser step ``step`` (0-based) under ``tc``'s schedule.

    ``iterations`` (default ``tc.iterations``) is where the cosine schedule ends.
    """
    warm = max(0, int(tc.warmup_steps))
    scale = (step + 1) / warm if step < warm else 1.0
    if tc.lr_schedule == 'cosine':
        span = max(1, int(tc.iterations if iterations is None else iterations) - warm)
        t = min(1.0, max(0, step - warm) / span)
        lo = tc.lr_min_fraction
        scale *= lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * t))
    return tc.lr * scale


def collate(samples: List[Sample]) -> Dict[str, object]:
    """Stack samples into tensors, with one neural-field target view chosen per sample.

    Samples can carry different numbers of views (a keyframe with its ring of views, a chain
    frame with only the input view), so the view is picked here (numpy's RNG, seeded per
    worker), as the original picks one target view per step.
    """
    picks = [int(np.random.randint(len(s.target_rgb))) for s in samples]

    def one_view(name: str) -> np.ndarray:
        return np.stack([getattr(s, name)[i : i + 1] for s, i in zip(samples, picks)])

    out: Dict[str, object] = {
        'voxels': torch.from_numpy(np.stack([s.voxels for s in samples])),
        'proprio': torch.from_numpy(np.stack([s.proprio for s in samples])),
        'trans_index': torch.from_numpy(np.stack([s.target.trans_index for s in samples])).long(),
        'rot_bins': torch.from_numpy(np.stack([s.target.rot_bins for s in samples])).long(),
        'gripper_open': torch.tensor([s.target.gripper_open for s in samples]).long(),
        'ignore_collisions': torch.tensor([s.target.ignore_collisions for s in samples]).long(),
        'instruction': [s.instruction for s in samples],
        'target_rgb': torch.from_numpy(one_view('target_rgb')),
        'target_depth': torch.from_numpy(one_view('target_depth')),
        'target_K': torch.from_numpy(one_view('target_K')).float(),
        'target_T': torch.from_numpy(one_view('target_T')).float(),
    }
    if all(s.target_feat is not None for s in samples):
        out['target_feat'] = torch.from_numpy(one_view('target_feat'))
    return out


def sample_rays(
    batch: Dict[str, torch.Tensor], n_rays: int, gen: torch.Generator
) -> Dict[str, torch.Tensor]:
    """One random target view per sample and ``n_rays`` random pixels of it -> rays and targets."""
    rgb = batch['target_rgb']  # [B, V, h, w, 3]
    b, v, h, w, _ = rgb.shape
    vi = torch.randint(0, v, (b,), generator=gen)
    pix = torch.randint(0, h * w, (b, n_rays), generator=gen)
    ar = torch.arange(b)
    ys, xs = pix // w, pix % w
    uv = torch.stack([xs, ys], -1).float()
    origins, dirs = camera_rays(batch['target_K'][ar, vi], batch['target_T'][ar, vi], uv)
    out = {
        'origins': origins,
        'dirs': dirs,
        'rgb': rgb[ar, vi].reshape(b, h * w, 3).gather(1, pix[..., None].expand(-1, -1, 3)).float()
        / 255.0,
        'depth': batch['target_depth'][ar, vi].reshape(b, h * w).gather(1, pix),
    }
    if 'target_feat' in batch:
        f = batch['target_feat'][ar, vi]  # [B, C, h, w]
        out['feat'] = (
            f.reshape(b, f.shape[1], h * w)
            .gather(2, pix[:, None].expand(-1, f.shape[1], -1))
            .transpose(1, 2)
        )
    return out


class TrainStep(nn.Module):
    """Loss of one batch (policy cross-entropies + weighted field losses); DDP wraps this."""

    def __init__(self, model: GNFactorModel):
        super().__init__()
        self.model = model

    def forward(
        self, batch: Dict[str, torch.Tensor], rays: Optional[Dict[str, torch.Tensor]]
    ) -> Dict[str, torch.Tensor]:
        cfg = self.model.cfg
        field_on = self.model.field is not None and rays is not None
        out = self.model.policy(
            batch['voxels'], batch['proprio'], batch['lang'], scene_volume=field_on
        )
        losses = policy_losses(
            out,
            batch['trans_index'],
            batch['rot_bins'],
            batch['gripper_open'],
            batch['ignore_collisions'],
        )
        total = sum(losses.values())
        if field_on:
            volume = out['volume']
            renders = render_rays(
                lambda p, d: self.model.field(volume, p, d),
                rays['origins'],
                rays['dirs'],
                cfg.field,
                depth_hint=rays['depth'],
                stratified=True,
            )
            fl = field_losses(renders, rays['rgb'], rays.get('feat'))
            losses['rgb'] = fl['rgb']
            total = total + cfg.field.lambda_recon * fl['rgb']
            if 'feat' in fl:
                losses['feat'] = fl['feat']
                total = total + cfg.field.lambda_feat * fl['feat']
        losses['total'] = total
        return losses


@torch.no_grad()
def render_view(
    model: GNFactorModel,
    volume: torch.Tensor,
    K: torch.Tensor,
    T: torch.Tensor,
    h: int,
    w: int,
    chunk: int = 4096,
) -> Dict[str, np.ndarray]:
    """Render a full h x w view (fine pass, no stratification) to inspect: rgb, depth, feature."""
    ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing='ij')
    uv = torch.stack([xs, ys], -1).reshape(1, -1, 2).float().to(volume.device)
    origins, dirs = camera_rays(K[None].to(volume.device), T[None].to(volume.device), uv)
    rgb, depth, feat = [], [], []
    for s in range(0, h * w, chunk):
        r = render_rays(
            lambda p, d: model.field(volume, p, d),
            origins[:, s : s + chunk],
            dirs[:, s : s + chunk],
            model.cfg.field,
            stratified=False,
        )
        res = r.get('fine', r['coarse'])
        rgb.append(res.rgb.float())
        depth.append(res.depth.float())
        feat.append(res.feat.float())
    f = torch.cat(feat, 1)[0]
    # Feature image: the first three principal directions, scaled to [0, 1].
    fc = f - f.mean(0)
    _, _, vt = torch.linalg.svd(fc, full_matrices=False)
    proj = fc @ vt[:3].T
    proj = (proj - proj.min(0).values) / (proj.max(0).values - proj.min(0).values + 1e-8)
    return {
        'rgb': torch.cat(rgb, 1)[0].reshape(h, w, 3).clamp(0, 1).cpu().numpy(),
        'depth': torch.cat(depth, 1)[0].reshape(h, w).cpu().numpy(),
        'feat': proj.reshape(h, w, -1).cpu().numpy(),
    }


def _save_png(path: Path, img: np.ndarray) -> None:
    from PIL import Image

    if img.ndim == 2:
        img = (img - img.min()) / (img.max() - img.min() + 1e-8)
    Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8)).save(path)


def keyframe_balanced_weights(keyframe_numbers: Sequence[int]) -> np.ndarray:
    """Return sampling weights that draw every keyframe number equally often: 1 / its count."""
    kf = np.asarray(keyframe_numbers, dtype=np.int64)
    counts = np.bincount(kf)
    return 1.0 / counts[kf]


def task_uniform_weights(
    tasks: Sequence[str], task_weights: Optional[Dict[str, float]] = None
) -> Tuple[Optional[np.ndarray], Dict[str, float]]:
    """Return sampling weights that draw each task by its weight and its samples alike.

    ``tasks``: each sample's task; ``task_weights``: relative weights (1 for a task not named).
    Returns (weights per sample, or None where that is uniform sampling, i.e. one task; each
    task's share of the draws). ValueError for a weight that names no task of the data (a
    typo would otherwise leave the weighting off without a word).
    """
    task_weights = task_weights or {}
    names, inverse, counts = np.unique(
        np.asarray(list(tasks), dtype=str), return_inverse=True, return_counts=True
    )
    names = [str(t) for t in names]
    unknown = sorted(set(task_weights) - set(names))
    if unknown:
        raise ValueError(
            f'train.task_weights names {unknown}: not a task of the data '
            f'({", ".join(names) or "no samples"})'
        )
    per_task = np.asarray([float(task_weights.get(t, 1.0)) for t in names])
    shares = {t: float(w) for t, w in zip(names, per_task / per_task.sum())}
    if len(names) <= 1:
        return None, shares
    return (per_task / counts)[inverse], shares


def stream_seed(*keys: int) -> int:
    """Return a 63-bit seed for one stream of random numbers, e.g. (train.seed, rank, step)."""
    return int(np.random.SeedSequence([int(k) for k in keys]).generate_state(2, np.uint64)[0]) >> 1


class PositionSampler(torch.utils.data.Sampler):
    """Endless sample indices where the i-th index depends only on (seed, i): resumable exactly.

    Indices are drawn with replacement, uniformly or from fixed weights (keyframe-balanced),
    ``chunk`` at a time from a generator seeded by (seed, chunk number); ``start`` skips to
    position ``start`` (a resumed run: step x batch size), so N steps and a resume for M more
    draw the same indices as N + M steps in one go. (torch's WeightedRandomSampler draws all of
    num_samples up front, and a generator's position is lost with the process.)
    """

    def __init__(
        self,
        size: int,
        seed: int,
        weights: Optional[Sequence[float]] = None,
        start: int = 0,
        chunk: int = 1024,
    ) -> None:
        self.size, self.seed, self.start, self.chunk = int(size), int(seed), int(start), int(chunk)
        self.weights = None if weights is None else torch.as_tensor(np.asarray(weights, np.float64))

    def _chunk(self, c: int) -> List[int]:
        gen = torch.Generator().manual_seed(stream_seed(self.seed, c))
        if self.weights is None:
            return torch.randint(0, self.size, (self.chunk,), generator=gen).tolist()
        return torch.multinomial(self.weights, self.chunk, True, generator=gen).tolist()

    def __iter__(self):
        c, offset = divmod(self.start, self.chunk)
        while True:
            yield from self._chunk(c)[offset:]
            c, offset = c + 1, 0

    def __len__(self) -> int:
        return 10**9


# Zero-initialised layers: LAMB's norm-proportional step would keep them at zero (optim.Lamb).
PLAIN_STEP_PREFIXES = (
    'policy.proprio_skip.',
    'policy.lang_latents.',
    'policy.lang_film.',
    'policy.lang_match.',
    'policy.lang_gate.',
)


def optimizer_groups(model: nn.Module) -> List[dict]:
    """Return LAMB parameter groups: the zero-initialised layers without the trust ratio.

    Frozen parameters (requires_grad False: train.train_only) are in no group.
    """
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    plain = [p for n, p in named if n.startswith(PLAIN_STEP_PREFIXES)]
    rest = [p for n, p in named if not n.startswith(PLAIN_STEP_PREFIXES)]
    return [{'params': rest}] + ([{'params': plain, 'adapt': False}] if plain else [])


def freeze_all_but(model: nn.Module, prefixes: Sequence[str]) -> List[str]:
    """Leave only parameters named with one of ``prefixes`` trainable (train.train_only).

    Empty ``prefixes``: everything trains. Returns the trainable names; ValueError when a
    prefix names no parameter (a typo would otherwise freeze the whole model).
    """
    names = [n for n, _ in model.named_parameters()]
    if not prefixes:
        return names
    unused = [p for p in prefixes if not any(n.startswith(p) for n in names)]
    if unused:
        raise ValueError(f'train.train_only: no parameter name starts with {unused}')
    keep = tuple(prefixes)
    for n, p in model.named_parameters():
        p.requires_grad_(n.startswith(keep))
    return [n for n in names if n.startswith(keep)]


# How many of a task's instructions the checkpoint-time language check compares (a forward each).
INSTRUCTION_CHECK_MAX = 8


def instructions_to_compare(episodes: Sequence[dict], instruction: str) -> List[str]:
    """Return the instructions trained for ``instruction``'s task, ``instruction`` first.

    episodes: the sample cache's episode infos. At most INSTRUCTION_CHECK_MAX, the rest in sorted
    order; all of the cache's instructions when the episodes do not say their task.
    """
    task = next((e.get('task') for e in episodes if e.get('instruction') == instruction), None)
    same = {
        e['instruction']
        for e in episodes
        if 'instruction' in e and (task is None or e.get('task') == task)
    }
    same.discard(instruction)
    return [instruction] + sorted(same)[: INSTRUCTION_CHECK_MAX - 1]


def instruction_check(
    model: GNFactorModel, tensors: Dict[str, torch.Tensor], instructions: Sequence[str], lang_enc
) -> Optional[dict]:
    """How much the instructions move the translation head on the batch's first observation.

    Returns {'max_logit_change', 'target_shift', 'instructions'} (None for fewer than two
    instructions): inspect_model.instruction_sensitivity's figures, recorded in each
    checkpoint's card so an instruction-blind policy is seen before it is evaluated
    (docs/model.md). No gradient, eval mode, no random draw: the training run is unchanged by it.
    """
    if len(instructions) < 2:
        return None
    voxels, proprio = tensors['voxels'][:1], tensors['proprio'][:1]
    dev = voxels.device
    langs = [lang_enc.encode([t]).to(dev) for t in instructions]
    sens = instruction_sensitivity(model.policy, voxels, proprio, langs)
    return {
        'max_logit_change': round(sens.logit_change, 6),
        'target_shift': round(sens.target_shift, 6),
        'instructions': list(instructions),
    }


def latest_checkpoint(out_dir: Path) -> Optional[Path]:
    """Return the newest complete step_* checkpoint under out_dir/checkpoints."""
    ck = out_dir / 'checkpoints'
    cands = (
        sorted(p for p in ck.glob('step_*') if (p / 'manifest.json').is_file())
        if ck.is_dir()
        else []
    )
    return cands[-1] if cands else None


def training_card(
    cfg: GNFactorConfig,
    episodes: Sequence[dict],
    sources: Sequence[Tuple[DataSource, List[str]]],
    *,
    step: int,
    wall_seconds: float,
    language_encoder: str,
    device: torch.device,
    feature_loss: bool,
    command: str = '',
    init_from: Optional[dict] = None,
    instruction_check: Optional[dict] = None,
) -> ModelCard:
    """Return the model card of a checkpoint at ``step`` (model_sha256 is set when it is saved).

    episodes: the sample cache's episode infos; sources: episode_dataset.describe_sources of the
    `--data` arguments (empty when train() was given a cache directly); wall_seconds: the run's
    training time so far, resumed runs included; init_from: :func:`initial_weights`' record of
    the weights the run started from (train --init), None for a run from scratch;
    instruction_check: :func:`instruction_check`'s record at this step (None: not measured).
    """
    labels = {bag: src.label() for src, bags in sources for bag in bags}
    tasks = tasks_from_episodes(episodes, labels)
    caches = [src.label() for src, bags in sources if not bags]
    for t in tasks:
        if not t.sources:
            t.sources = list(caches)
    unknown = unknowns_of(episodes)
    if not sources:
        unknown.append('the training sources (train() was given a sample cache directly)')
    gpu = torch.cuda.get_device_name(device) if device.type == 'cuda' else ''
    return ModelCard(
        config={'name': cfg.name, 'sha256': config_sha256(cfg.to_dict())},
        training={
            'steps': int(step),
            'wall_seconds': round(float(wall_seconds), 1),
            'machine': machine_description(str(device), torch.__version__, gpu),
            'language_encoder': language_encoder,
            'feature_loss': bool(feature_loss),
            'command': command,
            'date': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
            **({'init_from': init_from} if init_from else {}),
            **({'instruction_check': instruction_check} if instruction_check else {}),
        },
        data={
            'episodes': len(episodes),
            'tasks': [asdict(t) for t in tasks],
            'sources': [asdict(src) for src, _ in sources],
        },
        unknown=unknown,
    )


class InitError(ValueError):
    """`--init` names weights this run cannot start from; the message says why."""


def initial_weights(
    directory: PathLike, model: nn.Module, cfg: GNFactorConfig, language_encoder: str
) -> Tuple[Dict[str, torch.Tensor], dict]:
    """Read the weights a fine-tuning run starts from (train --init) and their card record.

    The checkpoint in ``directory`` must fit ``model`` tensor for tensor and share ``cfg``'s
    scene (bounds in metres, link_base; grid) and language encoder: the voxels and the
    instruction features mean the same to both. A run without the field starts its policy from
    a field-on checkpoint (the field's tensors are left out, as load_model does). An instruction
    route the checkpoint lacks (model.INSTRUCTION_ROUTE_PREFIXES) keeps ``model``'s own
    initialisation, the identity, so the run starts from the checkpoint's function. InitError (a
    ValueError) says what differs. Returns (state dict, the card's ``training.init_from``:
    checkpoint, model_sha256, config, steps, tasks, and ``added``: the routes' tensors added).
    """
    try:
        init_cfg, state, manifest = read_checkpoint(directory)
        if getattr(model, 'field', None) is None:
            state = {k: v for k, v in state.items() if not k.startswith('field.')}
        own = model.state_dict()
        routes = INSTRUCTION_ROUTE_PREFIXES
        added = sorted(k for k in own if k.startswith(routes) and k not in state)
        state = {**state, **{k: own[k] for k in added}}
        check_state_dict(model, state)
        check_scene(cfg, init_cfg.model.scene_bounds, init_cfg.model.grid_size)
    except (ValueError, FileNotFoundError) as exc:
        raise InitError(f'--init {directory}: {exc}') from None
    theirs = (manifest.get('extra') or {}).get('language_encoder_name')
    if theirs is not None and theirs != language_encoder:
        raise InitError(
            f'--init {directory}: trained with language encoder {theirs}, this run uses '
            f'{language_encoder}'
        )
    card = read_card(directory)
    record = {
        'checkpoint': str(directory),
        'model_sha256': manifest.get('model_sha256', ''),
        'config': init_cfg.name,
        'steps': int(manifest.get('step', 0)),
        # The initial weights' own tasks, and theirs in turn: what the weights have seen.
        'tasks': [asdict(t) for t in card.trained_tasks()] if card is not None else [],
        **({'added': added} if added else {}),
    }
    return state, record


def train(
    cfg: GNFactorConfig,
    data_dir: str,
    out_dir: str,
    voxelize: VoxelizeFn,
    iterations: Optional[int] = None,
    device: Optional[str] = None,
    resume: Union[bool, str] = True,
    progress: bool = True,
    sources: Sequence[Tuple[DataSource, List[str]]] = (),
    command: str = '',
    stop_at: Optional[int] = None,
    init_from: Optional[PathLike] = None,
) -> Dict[str, float]:
    """Train from a sample cache; returns the last logged losses (rank 0). See module docstring.

    Each checkpoint gets its model card (gnfactor_policy.card); ``sources`` and ``command`` go
    into it (see :func:`training_card`). ``resume``: True continues from the newest checkpoint
    if there is one, 'required' insists on one (ValueError without), False starts afresh.
    ``stop_at``: stop after this step with a checkpoint, the schedule still that of
    ``iterations``; a later call continues exactly (as does one after SIGINT/SIGTERM, which stop
    after the step in progress). ``init_from``: a checkpoint directory whose weights a fresh run
    starts from (fine-tuning: the optimizer, schedule and step start anew); a resumed run keeps
    the record of the weights it started from, and must name the same ones.
    """
    world = int(os.environ.get('WORLD_SIZE', '1'))
    rank = int(os.environ.get('RANK', '0'))
    local_rank = int(os.environ.get('LOCAL_RANK', '0'))
    if device is None:
        device = f'cuda:{local_rank}' if torch.cuda.is_available() else 'cpu'
    dev = torch.device(device)
    if dev.type == 'cuda':
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group('nccl' if dev.type == 'cuda' else 'gloo')
    if iterations is not None and iterations != cfg.train.iterations:
        # The config saved with the run and each checkpoint records the schedule actually run.
        cfg = copy.deepcopy(cfg)
        cfg.train.iterations = int(iterations)
    tc = cfg.train
    seed_everything(tc.seed + rank)
    out = Path(out_dir)
    is_main = rank == 0
    if is_main:
        (out / 'images').mkdir(parents=True, exist_ok=True)
        cfg.to_yaml(out / 'config.yaml')

    lang_enc = build_language_encoder(cfg.language)
    dataset = SampleCache(data_dir, cfg, voxelize, augment=tc.augment, seed=tc.seed + 1000 * rank)
    if len(dataset) == 0:
        raise ValueError(f'sample cache {data_dir}: no samples')
    if cfg.teacher.kind != 'none' and cfg.field.enabled and not dataset.manifest.get('teacher'):
        raise ValueError(
            f'teacher.kind is {cfg.teacher.kind} but sample cache {data_dir} holds no teacher '
            f'features: the `train` command fills them (data.fill_teacher_features)'
        )
    lang_enc.encode(dataset.instructions())  # every instruction encoded once, then cached

    model = GNFactorModel(cfg, lang_width=lang_enc.width).to(dev)
    memory_format = torch.channels_last_3d if tc.channels_last else torch.contiguous_format
    model.policy.to(memory_format=memory_format)
    trainable = freeze_all_but(model, tc.train_only)
    if tc.train_only and is_main:
        log.info('train.train_only: %d of the tensors train: %s', len(trainable), trainable)
    opt = Lamb(
        optimizer_groups(model),
        lr=tc.lr,
        betas=tuple(tc.betas),
        eps=tc.eps,
        weight_decay=tc.weight_decay,
        trust_clip=tc.trust_clip,
    )
    step = 0
    wall_before = 0.0  # training wall time of the run before this resume, s
    rng_saved = None  # the torch RNG states the checkpoint was saved with
    init_record = None  # the card's training.init_from
    ck = latest_checkpoint(out) if resume else None
    if ck is not None:
        _, state, _ = read_checkpoint(ck)
        check_state_dict(model, state)
        model.load_state_dict(state)
        step = load_optimizer_state(ck, opt)
        rng_saved = load_trainer_state(ck).get('rng')
        previous = read_card(ck)
        wall_before = float((previous.training if previous else {}).get('wall_seconds') or 0.0)
        init_record = (previous.training if previous else {}).get('init_from')
        if init_from is not None:
            given = sha256_file(Path(init_from) / 'model.safetensors')
            if (init_record or {}).get('model_sha256') != given:
                raise InitError(
                    f'--init {init_from}: the run in {out} did not start from these weights '
                    f'(its card: {(init_record or {}).get("checkpoint", "from scratch")}); '
                    f'resume it without --init, or give another --out'
                )
        if is_main:
            log.info('resumed from %s at step %d', ck, step)
    elif resume == 'required':
        raise ValueError(f'--resume: no checkpoint to resume from in {out / "checkpoints"}')
    elif init_from is not None:
        state, init_record = initial_weights(init_from, model, cfg, lang_enc.name)
        model.load_state_dict(state)
        if is_main:
            log.info('initialised from %s (step %d)', init_from, init_record['steps'])
    stepper: nn.Module = TrainStep(model)
    if world > 1:
        stepper = nn.parallel.DistributedDataParallel(
            stepper, device_ids=[dev.index] if dev.type == 'cuda' else None
        )

    total_iters = tc.iterations
    stop = total_iters if stop_at is None else min(int(stop_at), total_iters)
    # Every random stream is a function of (seed, rank, step or position), or saved with the
    # checkpoint (torch's global RNG: dropout, stratified ray samples), so a resumed run goes on
    # exactly as one that never stopped (with train.num_workers 0; workers draw on their own).
    weights = None
    if tc.sampling == 'keyframe_balanced':
        weights = keyframe_balanced_weights(dataset.keyframe_numbers())
    elif tc.sampling == 'task_uniform':
        weights, shares = task_uniform_weights(dataset.task_names(), tc.task_weights)
        if is_main and len(shares) > 1:
            log.info(
                "task_uniform sampling, each task's share of the draws: %s",
                ', '.join(f'{t or "(no task)"} {100 * v:.1f} %' for t, v in shares.items()),
            )
    sampler = PositionSampler(
        len(dataset), stream_seed(tc.seed, rank, 1), weights, start=step * tc.batch_size
    )
    dataset.calls = step * tc.batch_size  # the augmentation draw of each sample read
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=tc.batch_size,
        sampler=sampler,
        collate_fn=collate,
        num_workers=tc.num_workers,
        persistent_workers=tc.num_workers > 0,
    )
    it = iter(loader)  # (draws a base seed from torch's global RNG: restore it after this)
    if rng_saved is not None:
        torch.set_rng_state(torch.tensor(rng_saved['torch'], dtype=torch.uint8))
        if dev.type == 'cuda' and rng_saved.get('cuda') is not None:
            torch.cuda.set_rng_state(torch.tensor(rng_saved['cuda'], dtype=torch.uint8), dev)
    feat_on = None
    writer = None
    if is_main:
        from tensorboardX import SummaryWriter

        writer = SummaryWriter(str(out / 'tb'))
    use_bf16 = tc.bf16 and dev.type == 'cuda'
    from tqdm import tqdm

    bar = tqdm(total=total_iters, initial=step, disable=not (progress and is_main), unit='it')
    last: Dict[str, float] = {}
    model.train()
    t0, start_step = time.time(), step
    interrupted = _StopOnSignal()
    while step < stop:
        np.random.seed(stream_seed(tc.seed, rank, 2, step) % 2**32)  # collate's view picks
        ray_gen = torch.Generator().manual_seed(stream_seed(tc.seed, rank, 3, step))
        batch = next(it)
        if feat_on is None:
            feat_on = 'target_feat' in batch
            if is_main and model.field is not None and not feat_on:
                log.warning(
                    'no teacher features in the cache (teacher.kind: none): the feature loss is '
                    'switched off'
                )
            if feat_on and batch['target_feat'].shape[2] != cfg.field.feature_dim:
                raise ValueError(
                    f'teacher features have {batch["target_feat"].shape[2]} channels but '
                    f'field.feature_dim is {cfg.field.feature_dim}'
                )
        batch['lang'] = lang_enc.encode(batch['instruction'])
        tensors = {
            k: (v.to(dev, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
        }
        tensors['voxels'] = tensors['voxels'].contiguous(memory_format=memory_format)
        rays = None
        if model.field is not None:
            rays = {
                k: v.to(dev)
                for k, v in sample_rays(batch, cfg.field.rays_per_step, ray_gen).items()
            }
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=use_bf16):
            losses = stepper(tensors, rays)
        lr = lr_at(step, tc, total_iters)
        for group in opt.param_groups:
            group['lr'] = lr
        opt.zero_grad(set_to_none=True)
        losses['total'].backward()
        opt.step()
        step += 1
        bar.update(1)
        requested = interrupted.requested
        if world > 1:  # every rank stops after the same step
            flag = torch.tensor([float(requested)], device=dev)
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            requested = bool(flag.item())
        stopping = step == stop or requested
        if is_main and (step % tc.log_every == 0 or step == total_iters):
            last = {k: float(v.detach()) for k, v in losses.items()}
            for k, v in last.items():
                writer.add_scalar(f'loss/{k}', v, step)
            with open(out / 'losses.jsonl', 'a') as f:  # the same scalars, for scripts and tests
                f.write(json.dumps({'step': step, 'lr': lr, **last}) + '\n')
            writer.add_scalar('time/step_s', (time.time() - t0) / max(1, step - start_step), step)
            writer.add_scalar('train/lr', lr, step)
            bar.set_postfix(loss=f'{last["total"]:.3f}')
        if (
            is_main
            and model.field is not None
            and (step % tc.image_every == 0 or step == total_iters)
        ):
            _log_images(model, tensors, writer, out / 'images', step)
        if is_main and (step % tc.checkpoint_every == 0 or stopping):
            check = instruction_check(
                model,
                tensors,
                instructions_to_compare(dataset.episode_infos(), batch['instruction'][0]),
                lang_enc,
            )
            if check is not None:
                shift = check['target_shift']
                writer.add_scalar('language/max_logit_change', check['max_logit_change'], step)
                writer.add_scalar('language/target_shift', shift, step)
                if shift < INSTRUCTION_IGNORED_BELOW:
                    log.warning(
                        'step %d: the instructions %s move at most %.2g of the translation '
                        "head's probability: the policy ignores its instruction (docs/model.md)",
                        step,
                        check['instructions'],
                        shift,
                    )
            card = training_card(
                cfg,
                dataset.episode_infos(),
                sources,
                step=step,
                wall_seconds=wall_before + time.time() - t0,
                language_encoder=lang_enc.name,
                device=dev,
                feature_loss=bool(feat_on),
                command=command,
                init_from=init_record,
                instruction_check=check,
            )
            save_checkpoint(
                out / 'checkpoints' / f'step_{step:07d}',
                model,
                cfg,
                step,
                opt,
                extra={'language_encoder_name': lang_enc.name},
                card=card,
                trainer_state={'rng': _rng_state(dev)},
            )
        if stopping and step < total_iters:
            if is_main:
                log.info(
                    'stopped at step %d of %d; the same command resumes exactly', step, total_iters
                )
            break
        if world > 1 and (step % tc.checkpoint_every == 0):
            dist.barrier()
    bar.close()
    interrupted.restore()
    if writer is not None:
        writer.close()
    if world > 1:
        dist.barrier()
    return last


def _rng_state(dev: torch.device) -> dict:
    """Return torch's global RNG states as JSON-able lists (trainer.json)."""
    return {
        'torch': torch.get_rng_state().tolist(),
        'cuda': torch.cuda.get_rng_state(dev).tolist() if dev.type == 'cuda' else None,
    }


class _StopOnSignal:
    """Turn SIGINT/SIGTERM into a request to stop after the step in progress (and save it).

    A KeyboardInterrupt inside the optimiser step could leave half-updated weights; this way
    Ctrl-C saves a checkpoint that resumes exactly. A second signal interrupts at once.
    """

    def __init__(self) -> None:
        self.requested = False
        self._old = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        if self.requested:
            self.restore()
            raise KeyboardInterrupt
        self.requested = True
        log.warning('signal %d: stopping after this step (a checkpoint is saved)', signum)

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def _log_images(
    model: GNFactorModel, batch: Dict[str, torch.Tensor], writer, img_dir: Path, step: int
) -> None:
    was_training = model.training
    model.eval()
    with torch.no_grad():
        vol = model.policy(
            batch['voxels'][:1], batch['proprio'][:1], batch['lang'][:1], scene_volume=True
        )['volume']
        rgb = batch['target_rgb'][0, 0]
        h, w = rgb.shape[:2]
        imgs = render_view(model, vol, batch['target_K'][0, 0], batch['target_T'][0, 0], h, w)
    imgs['gt'] = rgb.cpu().numpy().astype(np.float32) / 255.0
    for name, img in imgs.items():
        _save_png(img_dir / f'step_{step:07d}_{name}.png', img)
        if img.ndim == 3:
            writer.add_image(f'render/{name}', np.clip(img, 0, 1), step, dataformats='HWC')
    if was_training:
        model.train()


EXIT_STOPPED = 3  # train's exit code when a signal stopped it before its last step


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line entry point; its exit code.

    0 when trained to the last step, 2 on bad arguments or a bad teacher, EXIT_STOPPED (3) when
    SIGINT/SIGTERM stopped it earlier (a checkpoint saved; the same command resumes).
    """
    ap = argparse.ArgumentParser(
        description='Train GNFactor from a sample cache (see docs/model.md).'
    )
    ap.add_argument('--config', required=True, help='YAML file or bundled name (tiny, full)')
    ap.add_argument(
        '--data',
        required=True,
        nargs='+',
        help='sample cache directory (gnfactor_policy.data.build_cache), or recorded episodes '
        '(collect index.json files, their directories or folders of bags; several are joined '
        'in order): their cache is built (resumably) in OUT/sample_cache first',
    )
    ap.add_argument(
        '--cache-workers', type=int, default=2, help='processes building a cache from bags'
    )
    ap.add_argument('--out', required=True, help='output directory (checkpoints, tb, images)')
    ap.add_argument('--iterations', type=int, default=None, help='override train.iterations')
    ap.add_argument('--device', default=None, help='cpu, cuda, cuda:N (default: cuda if available)')
    resume = ap.add_mutually_exclusive_group()
    resume.add_argument(
        '--no-resume', action='store_true', help='start fresh even if checkpoints exist'
    )
    resume.add_argument(
        '--resume',
        action='store_true',
        help='continue exactly from the newest checkpoint in --out, and fail if there is none '
        '(the default continues when there is one, else starts)',
    )
    ap.add_argument(
        '--stop-at',
        type=int,
        default=None,
        help='stop after this step with a checkpoint (the schedule stays that of the full '
        'run; run the command again to continue). Ctrl-C also stops after the current step',
    )
    ap.add_argument('--threads', type=int, default=0, help='torch CPU threads (0 = torch default)')
    ap.add_argument(
        '--init',
        default=None,
        metavar='CHECKPOINT',
        help="fine-tune: start from this checkpoint directory's weights (same architecture, "
        'scene and language encoder) with a fresh optimizer and schedule; the card records it',
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='[%(levelname)s] %(name)s: %(message)s')
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = GNFactorConfig.from_yaml(args.config)
    from .episode_dataset import describe_sources, prepare_training_data
    from .teacher import TeacherError, build_teacher

    rank = int(os.environ.get('RANK', '0'))
    if args.resume and latest_checkpoint(Path(args.out)) is None:
        print(
            f'train: error: --resume: no checkpoint in {Path(args.out) / "checkpoints"}',
            file=sys.stderr,
        )
        return 2
    if args.init is not None:  # before the data: a cache build can take minutes
        try:
            read_checkpoint(args.init)
        except (ValueError, FileNotFoundError) as exc:
            print(f'train: error: --init: {exc}', file=sys.stderr)
            return 2
    try:
        teacher = build_teacher(cfg.teacher) if cfg.field.enabled else None
    except TeacherError as exc:
        print(f'train: error: {exc}', file=sys.stderr)
        return 2
    if teacher is not None and teacher.channels != cfg.field.feature_dim:
        print(
            f'train: error: the teacher gives {teacher.channels}-channel features but '
            f'field.feature_dim is {cfg.field.feature_dim}: set field.feature_dim: '
            f'{teacher.channels}',
            file=sys.stderr,
        )
        return 2
    data = prepare_training_data(args.data, args.out, cfg, workers=args.cache_workers, rank=rank)
    if teacher is not None:
        # Features of every target view, once (cached by image hash); a resumed or given cache
        # made without them, or with another teacher, is completed here (rank 0; others wait).
        if rank == 0:
            fill_teacher_features(data, teacher)
        else:
            while json.loads((Path(data) / 'manifest.json').read_text()).get('teacher') != (
                teacher.name
            ):
                time.sleep(1.0)
    raw = sys.argv[1:] if argv is None else list(argv)
    try:
        result = train(
            cfg,
            data,
            args.out,
            perception_voxelizer(cfg),
            iterations=args.iterations,
            device=args.device,
            resume='required' if args.resume else not args.no_resume,
            stop_at=args.stop_at,
            init_from=args.init,
            sources=describe_sources(args.data),
            command=shlex.join(['ros2', 'run', 'gnfactor_policy', 'train', *raw]),
        )
    except InitError as exc:
        print(f'train: error: {exc}', file=sys.stderr)
        return 2
    if int(os.environ.get('RANK', '0')) == 0:
        print(json.dumps({'final_losses': result}))
    if dist.is_initialized():
        dist.destroy_process_group()
    # A run stopped by a signal is not finished: a caller that goes on to evaluate (the table7
    # protocol) must not take its last checkpoint for the final one.
    goal = cfg.train.iterations if args.iterations is None else args.iterations
    if args.stop_at is not None:
        goal = min(goal, args.stop_at)
    newest = latest_checkpoint(Path(args.out))
    reached = int(newest.name.split('_')[1]) if newest is not None else 0
    if reached < goal:
        print(
            f'train: stopped at step {reached} of {goal} (a signal); the same command resumes '
            'exactly',
            file=sys.stderr,
        )
        return EXIT_STOPPED
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
