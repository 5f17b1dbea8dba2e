"""`ros2 run gnfactor_policy inspect --config C`: parameter counts and forward shapes as JSON.

By default the forward pass runs on PyTorch's meta device (shapes without arithmetic, instant even
for `full`); `--device cpu` runs it for real and adds the wall time.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Dict, List, Optional

import torch

from .config import GNFactorConfig
from .field import render_rays
from .model import GNFactorModel, module_parameter_counts


def _shape(x) -> object:
    if torch.is_tensor(x):
        return list(x.shape)
    if isinstance(x, dict):
        return {k: _shape(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_shape(v) for v in x]
    return None


def inspect(cfg: GNFactorConfig, device: str = 'meta', rays: int = 8) -> Dict[str, object]:
    """Parameter counts per module and the shapes of one policy forward and one field render."""
    dev = torch.device(device)
    with torch.device(dev):
        model = GNFactorModel(cfg)
    model.eval()
    m = cfg.model
    n = m.grid_size
    shapes: Dict[str, object] = {}
    hooks = []

    def record(name: str):
        def hook(
            _mod, _inp, out
        ) -> None:  # returns None: a hook's return value would replace the output
            shapes.setdefault(name, _shape(out))

        return hook

    for name, mod in model.policy.named_children():
        hooks.append(mod.register_forward_hook(record(f'policy.{name}')))
    vox = torch.zeros(1, m.in_channels, n, n, n, device=dev)
    pro = torch.zeros(1, m.proprio_dim, device=dev)
    lang = torch.zeros(1, m.lang_tokens, cfg.language.width, device=dev)
    t0 = time.perf_counter()
    with torch.no_grad():
        out = model.policy(vox, pro, lang)
        if model.field is not None:
            origins = torch.zeros(1, rays, 3, device=dev)
            dirs = torch.ones(1, rays, 3, device=dev)
            ren = render_rays(
                lambda p, d: model.field(out['volume'], p, d),
                origins,
                dirs,
                cfg.field,
                stratified=False,
            )
            for k, r in ren.items():
                shapes[f'field.render.{k}'] = {
                    'rgb': _shape(r.rgb),
                    'depth': _shape(r.depth),
                    'feat': _shape(r.feat),
                    'samples_per_ray': int(r.t.shape[-1]),
                }
    elapsed = time.perf_counter() - t0
    for h in hooks:
        h.remove()
    result = {
        'config': cfg.name,
        'parameters': module_parameter_counts(model, 2),
        'policy_parameters': sum(p.numel() for p in model.policy.parameters()),
        'field_parameters': sum(p.numel() for p in model.field.parameters())
        if model.field is not None
        else 0,
        'inputs': {'voxels': list(vox.shape), 'proprio': list(pro.shape), 'lang': list(lang.shape)},
        'outputs': {k: list(v.shape) for k, v in out.items()},
        'module_outputs': shapes,
        'device': device,
    }
    if dev.type != 'meta':
        result['forward_s'] = round(elapsed, 4)
    return result


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(
        description='Print GNFactor parameter counts and forward shapes as JSON.'
    )
    ap.add_argument('--config', required=True, help='YAML file or bundled name (tiny, full)')
    ap.add_argument('--device', default='meta', help='meta (shapes only, default), cpu or cuda')
    args = ap.parse_args(argv)
    cfg = GNFactorConfig.from_yaml(args.config)
    print(json.dumps(inspect(cfg, args.device), indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
