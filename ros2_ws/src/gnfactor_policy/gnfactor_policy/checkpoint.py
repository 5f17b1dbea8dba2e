"""Checkpoints: a directory with model.safetensors, config.yaml and manifest.json.

- model.safetensors: every tensor of the model state (policy.* and field.*); no pickled code.
- config.yaml: the full :class:`GNFactorConfig` (scene bounds, grid size, episode length,
  language encoder, every size).
- manifest.json: format, step, sha256 of model.safetensors, and the name/shape/dtype of every
  tensor. Loading verifies the hash and the tensor names and shapes against the model it builds
  and raises ValueError saying what does not match.
- training state (optional): optimizer.safetensors (tensors) + trainer.json (step, param groups,
  and what `train` needs to continue exactly: the torch RNG states).
- card.json + README.md (optional): the model card (gnfactor_policy.card) of these weights.
Directories are written under a temporary name and renamed, so a crash never leaves half a
checkpoint under the final name.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Dict, Iterable, Optional, Tuple, Union

import torch
from safetensors.torch import load_file, save_file

from .card import ModelCard, write_card
from .config import GNFactorConfig

FORMAT = 'gnfactor-checkpoint-1'
PathLike = Union[str, Path]


def sha256_file(path: PathLike, block: int = 1 << 22) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        while True:
            chunk = f.read(block)
            if not chunk:
                break
            h.update(chunk)
    return h.hexdigest()


def _tensors_for_save(state: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    return {k: v.detach().to('cpu').contiguous() for k, v in state.items()}


def save_checkpoint(
    directory: PathLike,
    model: torch.nn.Module,
    cfg: GNFactorConfig,
    step: int = 0,
    optimizer: Optional[torch.optim.Optimizer] = None,
    extra: Optional[dict] = None,
    card: Optional[ModelCard] = None,
    trainer_state: Optional[dict] = None,
) -> Path:
    """Write a checkpoint directory atomically; returns its path.

    ``card``: the model card to write beside the weights (its model_sha256 is set here).
    ``trainer_state``: JSON-able values stored with the optimizer in trainer.json (resume).
    """
    out = Path(directory)
    tmp = out.with_name(f'.{out.name}.tmp')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    state = _tensors_for_save(model.state_dict())
    save_file(state, str(tmp / 'model.safetensors'), metadata={'format': FORMAT})
    cfg.to_yaml(tmp / 'config.yaml')
    manifest = {
        'format': FORMAT,
        'step': int(step),
        'model_sha256': sha256_file(tmp / 'model.safetensors'),
        'tensors': {
            k: {'shape': list(v.shape), 'dtype': str(v.dtype).replace('torch.', '')}
            for k, v in state.items()
        },
        'scene_bounds': list(cfg.model.scene_bounds),
        'grid_size': cfg.model.grid_size,
        'episode_length': cfg.data.episode_length,
        'language_encoder': cfg.language.encoder,
        'extra': extra or {},
    }
    if optimizer is not None:
        opt_tensors, opt_meta = _flatten_optimizer(optimizer)
        save_file(opt_tensors, str(tmp / 'optimizer.safetensors'))
        (tmp / 'trainer.json').write_text(
            json.dumps({'step': int(step), 'optimizer': opt_meta, **(trainer_state or {})})
        )
        manifest['optimizer_sha256'] = sha256_file(tmp / 'optimizer.safetensors')
    (tmp / 'manifest.json').write_text(json.dumps(manifest, indent=1))
    if card is not None:
        card.model_sha256 = manifest['model_sha256']
        write_card(tmp, card)
    if out.exists():
        old = out.with_name(f'.{out.name}.old')
        if old.exists():
            shutil.rmtree(old)
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)
    return out


def _flatten_optimizer(opt: torch.optim.Optimizer) -> Tuple[Dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors: Dict[str, torch.Tensor] = {}
    scalars: Dict[str, dict] = {}
    for pid, st in sd['state'].items():
        for key, val in st.items():
            if torch.is_tensor(val):
                tensors[f'{pid}.{key}'] = val.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[key] = val
    return tensors, {'param_groups': sd['param_groups'], 'scalars': scalars}


def load_optimizer_state(directory: PathLike, optimizer: torch.optim.Optimizer) -> int:
    """Restore optimizer state saved with the checkpoint; returns the step. No unpickling."""
    d = Path(directory)
    manifest = _read_manifest(d)
    opt_file = d / 'optimizer.safetensors'
    if not opt_file.is_file() or 'optimizer_sha256' not in manifest:
        raise ValueError(f'checkpoint {d}: no optimizer state (not a training checkpoint)')
    if sha256_file(opt_file) != manifest['optimizer_sha256']:
        raise ValueError(
            f'checkpoint {d}: optimizer.safetensors sha256 does not match manifest.json (corrupted)'
        )
    meta = json.loads((d / 'trainer.json').read_text())
    tensors = load_file(str(opt_file))
    state: Dict[int, dict] = {}
    for name, t in tensors.items():
        pid, key = name.split('.', 1)
        state.setdefault(int(pid), {})[key] = t
    for pid, sc in meta['optimizer']['scalars'].items():
        state.setdefault(int(pid), {}).update(sc)
    groups = meta['optimizer']['param_groups']
    if len(groups) != len(optimizer.param_groups):
        raise ValueError(
            f'checkpoint {d}: {len(groups)} optimizer parameter group(s), this model trains '
            f'{len(optimizer.param_groups)} (a run from before the plain-step group of '
            f'zero-initialised layers); start a new run (--no-resume)'
        )
    optimizer.load_state_dict({'state': state, 'param_groups': groups})
    # Saved tensors come back contiguous; give each the strides of its parameter (channels-last
    # volumes), or the optimiser's norms sum in another order and a resumed run drifts by
    # rounding from one that never stopped.
    for group in optimizer.param_groups:
        for p in group['params']:
            st = optimizer.state.get(p, {})
            for key, val in st.items():
                if torch.is_tensor(val) and val.shape == p.shape and val.stride() != p.stride():
                    st[key] = torch.empty_like(p, dtype=val.dtype).copy_(val)
    return int(meta['step'])


def load_trainer_state(directory: PathLike) -> dict:
    """Return trainer.json of a training checkpoint (step, optimizer meta, train's extras)."""
    path = Path(directory) / 'trainer.json'
    if not path.is_file():
        raise ValueError(f'checkpoint {directory}: no trainer.json (not a training checkpoint)')
    return json.loads(path.read_text())


def _read_manifest(d: Path) -> dict:
    if not d.is_dir():
        raise FileNotFoundError(f'checkpoint {d}: no such directory')
    mpath = d / 'manifest.json'
    if not mpath.is_file():
        raise ValueError(f'checkpoint {d}: manifest.json missing (not a checkpoint directory?)')
    try:
        manifest = json.loads(mpath.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f'checkpoint {d}: manifest.json is not valid JSON ({exc})') from None
    if manifest.get('format') != FORMAT:
        raise ValueError(f'checkpoint {d}: format {manifest.get("format")!r}, expected {FORMAT!r}')
    return manifest


def read_checkpoint(directory: PathLike) -> Tuple[GNFactorConfig, Dict[str, torch.Tensor], dict]:
    """Verify and read (config, state dict, manifest) from a checkpoint directory."""
    d = Path(directory)
    manifest = _read_manifest(d)
    wfile = d / 'model.safetensors'
    if not wfile.is_file():
        raise ValueError(f'checkpoint {d}: model.safetensors missing')
    digest = sha256_file(wfile)
    if digest != manifest.get('model_sha256'):
        raise ValueError(
            f'checkpoint {d}: model.safetensors sha256 {digest[:12]}... does not match '
            f'manifest.json ({str(manifest.get("model_sha256"))[:12]}...): corrupted or replaced'
        )
    cfg = GNFactorConfig.from_yaml(d / 'config.yaml')
    try:
        state = load_file(str(wfile))
    except Exception as exc:  # safetensors raises its own error types for a damaged header
        raise ValueError(f'checkpoint {d}: model.safetensors unreadable ({exc})') from None
    listed = manifest.get('tensors', {})
    if set(listed) != set(state):
        raise ValueError(f'checkpoint {d}: tensors in model.safetensors differ from manifest.json')
    return cfg, state, manifest


def check_state_dict(
    model: torch.nn.Module, state: Dict[str, torch.Tensor], ignore_prefixes: Iterable[str] = ()
) -> None:
    """Raise ValueError listing missing, unexpected and wrongly shaped tensors."""
    ignore = tuple(ignore_prefixes)
    want = {k: v for k, v in model.state_dict().items()}
    have = {k: v for k, v in state.items() if not (ignore and k.startswith(ignore))}
    missing = sorted(set(want) - set(have))
    extra = sorted(set(have) - set(want))
    shapes = sorted(
        f'{k}: checkpoint {list(have[k].shape)} vs model {list(want[k].shape)}'
        for k in set(want) & set(have)
        if tuple(want[k].shape) != tuple(have[k].shape)
    )
    problems = []
    if missing:
        problems.append(f'missing tensors {missing[:8]}{" ..." if len(missing) > 8 else ""}')
    if extra:
        problems.append(f'unexpected tensors {extra[:8]}{" ..." if len(extra) > 8 else ""}')
    if shapes:
        problems.append(f'shape mismatches {shapes[:8]}{" ..." if len(shapes) > 8 else ""}')
    if problems:
        raise ValueError('checkpoint does not fit the model: ' + '; '.join(problems))


def load_model(
    directory: PathLike, with_field: bool = False, device: Union[str, torch.device] = 'cpu'
):
    """Build the model from a checkpoint's config and load its weights (field only if asked).

    Returns (model, cfg, manifest). The language width is read from the stored projection.
    """
    from .model import GNFactorModel

    cfg, state, manifest = read_checkpoint(directory)
    lang_w = state.get('policy.lang_proj.weight')
    width = int(lang_w.shape[1]) if lang_w is not None else cfg.language.width
    if width != cfg.language.width:
        raise ValueError(
            f'checkpoint {directory}: language.width {cfg.language.width} in config.yaml but '
            f'policy.lang_proj takes {width}'
        )
    model = GNFactorModel(cfg, lang_width=width, with_field=with_field and cfg.field.enabled)
    ignore = () if model.field is not None else ('field.',)
    check_state_dict(model, state, ignore)
    model.load_state_dict({k: v for k, v in state.items() if not (ignore and k.startswith(ignore))})
    return model.to(device), cfg, manifest


def check_scene(cfg: GNFactorConfig, scene_bounds, grid_size: int, atol: float = 1e-6) -> None:
    """Refuse an observation whose bounds/grid differ from the checkpoint's (ValueError)."""
    cb = [float(v) for v in cfg.model.scene_bounds]
    ob = [float(v) for v in scene_bounds]
    if int(grid_size) != cfg.model.grid_size:
        raise ValueError(
            f"grid size {grid_size} differs from the checkpoint's {cfg.model.grid_size}"
        )
    if len(ob) != 6 or any(abs(a - b) > atol for a, b in zip(cb, ob)):
        raise ValueError(f"scene bounds {ob} differ from the checkpoint's {cb}")
