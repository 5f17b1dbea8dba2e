"""`ros2 run gnfactor_policy inspect`: a config's shapes, or a checkpoint's model card.

- `inspect --config C`: parameter counts and forward shapes as JSON. By default the forward pass
  runs on PyTorch's meta device (shapes without arithmetic, instant even for `full`);
  `--device cpu` runs it for real and adds the wall time.
- `inspect --checkpoint DIR [--json]`: the checkpoint's model card (gnfactor_policy.card): what
  it was trained on, how, and its recorded evaluations; exit 1 when it has none.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence

import torch

from .card import CARD_NAME, read_checkpoint_card, render_markdown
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
        out = model.policy(vox, pro, lang, scene_volume=model.field is not None)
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


class InstructionSensitivity(NamedTuple):
    """How far the instructions move the translation head (:func:`instruction_sensitivity`)."""

    # max |logit_i - logit_0| over cells and instructions: 0 or float rounding (~1e-5 against
    # logits that span ~30) means the words do not reach the head at all.
    logit_change: float
    # max over instructions of the total-variation distance between the translation
    # distributions (softmax over every cell), in [0, 1]: how much of the predicted target's
    # probability the instruction moves. A change that leaves every cell's share as it was (a
    # shift of all logits) gives 0; sending the target to another button gives ~1.
    target_shift: float


@torch.no_grad()
def instruction_sensitivity(
    model: torch.nn.Module,
    voxels: torch.Tensor,
    proprio: torch.Tensor,
    langs: Sequence[torch.Tensor],
) -> InstructionSensitivity:
    """How much the instructions `langs` change the translation head's output on one observation.

    voxels [1, 10, X, Y, Z], proprio [1, 4], each instruction's token features [1, tokens,
    width]; every instruction is compared with the first. A check before shipping a
    language-conditioned checkpoint (train's card, scripts/language_probe.py): a policy that
    reads its instruction moves its target (target_shift ~1), one that ignores it does not.
    """
    was_training = model.training
    model.eval()
    try:
        logits = [model(voxels, proprio, lang)['trans'] for lang in langs]
    finally:
        model.train(was_training)
    return logits_sensitivity(logits)


def logits_sensitivity(logits: Sequence[torch.Tensor]) -> InstructionSensitivity:
    """:func:`instruction_sensitivity` of translation logits already computed, one per instruction.

    Each [B, ...] (flattened per row); every one is compared with the first. For a caller that
    needs the logits themselves too (scripts/language_probe.py --per-task) and so runs the
    forward passes once.
    """
    logits = [x.flatten(1).float() for x in logits]
    probs = [torch.softmax(x, dim=1) for x in logits]
    return InstructionSensitivity(
        logit_change=max(float((x - logits[0]).abs().max()) for x in logits),
        target_shift=max(float(0.5 * (p - probs[0]).abs().sum(1).max()) for p in probs),
    )


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(
        description="Print a config's parameter counts and forward shapes, or a checkpoint's card."
    )
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument('--config', help='YAML file or bundled name (tiny, full): shapes as JSON')
    what.add_argument('--checkpoint', help='checkpoint directory: print its model card')
    ap.add_argument('--device', default='meta', help='meta (shapes only, default), cpu or cuda')
    ap.add_argument('--json', action='store_true', help='--checkpoint: the card as JSON')
    args = ap.parse_args(argv)
    if args.checkpoint:
        return print_card(args.checkpoint, args.json)
    cfg = GNFactorConfig.from_yaml(args.config)
    print(json.dumps(inspect(cfg, args.device), indent=1))
    return 0


def print_card(directory: str, as_json: bool = False) -> int:
    """Print a checkpoint's card (Markdown, or JSON); 1 with a message on stderr without one."""
    d = Path(directory).expanduser()
    try:
        card, manifest = read_checkpoint_card(d)
    except (OSError, ValueError) as exc:  # CardError is a ValueError
        print(f'inspect: error: checkpoint {d}: {exc}', file=sys.stderr)
        return 1
    if card is None:
        print(
            f'inspect: error: checkpoint {d} has no {CARD_NAME} (written by train since '
            f'2026-12-20; this one: step {manifest.get("step")}, language encoder '
            f'{manifest.get("language_encoder")}): what it was trained on is not recorded',
            file=sys.stderr,
        )
        return 1
    print(json.dumps(card.to_dict(), indent=1) if as_json else render_markdown(card), end='')
    if as_json:
        print()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
