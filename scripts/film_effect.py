"""What `model.proprio_skip`'s FiLM does in a trained checkpoint, measured two ways (JSON).

1. Its weights (largest magnitude, norms) and, on cached samples, how far it moves the
   perceiver's output volume x (x * (1 + tanh(scale)) + shift): mean |tanh(scale)|, mean
   |shift| and mean |x|.
2. The checkpoint's predictions on the same samples (no augmentation) with the FiLM as trained
   and with it knocked out (weight and bias zero: the identity, as at initialisation): the
   argmax translation cell's error to the keyframe (m, link_base), the share within 2 cm, the
   gripper state and the rotation bins, overall and per keyframe number.

`--knockout-out DIR` also writes the knocked-out checkpoint (its config and manifest, a
`film_knockout` note in the manifest), so `evaluate --checkpoint DIR --split validation` measures
the closed loop without the FiLM against the checkpoint itself.

  . scripts/env.sh && python scripts/film_effect.py --checkpoint RUN/checkpoints/step_0005000 \
      --data RUN/sample_cache --samples 400
"""

from __future__ import annotations

import argparse
import copy
import json

import numpy as np
import torch

from gnfactor_policy.action import index_to_position, unflatten_index
from gnfactor_policy.card import read_checkpoint_card
from gnfactor_policy.checkpoint import load_model, save_checkpoint
from gnfactor_policy.data import SampleCache
from gnfactor_policy.language import build_language_encoder
from gnfactor_policy.train import collate, perception_voxelizer

FILM = 'proprio_skip'


@torch.no_grad()
def predictions(policy: torch.nn.Module, batches: list, cfg) -> dict:
    """Per-sample translation error (m), gripper and rotation correctness of `policy`."""
    err, grip, rot = [], [], []
    for batch, lang, positions in batches:
        out = policy(batch['voxels'], batch['proprio'], lang)
        flat = out['trans'].flatten(1).argmax(1).numpy()
        cells = unflatten_index(flat, cfg.model.grid_size)
        pred = index_to_position(cells, cfg.model.scene_bounds, cfg.model.grid_size)
        err += list(np.linalg.norm(pred - positions, axis=1))
        grip += list((out['grip'].argmax(1) == batch['gripper_open']).numpy())
        rot += list((out['rot'].argmax(2) == batch['rot_bins']).all(1).numpy())
    return {'error_m': np.array(err), 'gripper': np.array(grip), 'rotation': np.array(rot)}


def summary(p: dict, keyframes: np.ndarray) -> dict:
    """Medians and shares of `predictions`, overall and per keyframe number."""

    def one(mask: np.ndarray) -> dict:
        e = p['error_m'][mask]
        return {
            'samples': int(mask.sum()),
            'median_error_m': round(float(np.median(e)), 4),
            'within_2cm': round(float((e < 0.02).mean()), 3),
            'gripper_right': round(float(p['gripper'][mask].mean()), 3),
            'rotation_right': round(float(p['rotation'][mask].mean()), 3),
        }

    out = {'all': one(np.ones(len(keyframes), bool))}
    for k in sorted(set(keyframes.tolist())):
        out[f'keyframe_{k}'] = one(keyframes == k)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument('--data', required=True, help='the sample cache the checkpoint trained on')
    ap.add_argument('--samples', type=int, default=400, help='random cached samples (seeded)')
    ap.add_argument('--batch', type=int, default=8)
    ap.add_argument('--knockout-out', default=None, help='write the knocked-out checkpoint')
    ap.add_argument('--threads', type=int, default=0)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, cfg, manifest = load_model(args.checkpoint)
    model.eval().requires_grad_(False)
    film = getattr(model.policy, FILM, None)
    if film is None:
        raise SystemExit(f'{args.checkpoint}: model.proprio_skip is off, there is no FiLM')
    dataset = SampleCache(args.data, cfg, perception_voxelizer(cfg), augment=False)
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(dataset), min(args.samples, len(dataset)), replace=False))
    keyframes = np.array(dataset.keyframe_numbers())[idx]
    lang_enc = build_language_encoder(cfg.language)
    batches, moved = [], {'scale': [], 'shift': [], 'x': []}
    for start in range(0, len(idx), args.batch):
        samples = [dataset[int(i)] for i in idx[start : start + args.batch]]
        batch = collate(samples)
        lang = lang_enc.encode(batch['instruction'])
        batches.append((batch, lang, np.stack([s.position for s in samples])))

    # How far the FiLM moves the perceiver's output x (x * (1 + tanh(scale)) + shift).
    def film_hook(_module, _inputs, output):
        scale, shift = output.chunk(2, dim=1)
        moved['scale'].append(float(torch.tanh(scale).abs().mean()))
        moved['shift'].append(float(shift.abs().mean()))

    def perceiver_hook(_module, _inputs, output):
        moved['x'].append(float(output[:, cfg.model.lang_tokens :].abs().mean()))

    handles = [
        film.register_forward_hook(film_hook),
        model.policy.perceiver.register_forward_hook(perceiver_hook),
    ]
    trained = predictions(model.policy, batches, cfg)
    for h in handles:
        h.remove()
    weights = {
        'max_abs_weight': float(film.weight.abs().max()),
        'max_abs_bias': float(film.bias.abs().max()),
        'weight_norm': float(film.weight.norm()),
    }
    knocked = copy.deepcopy(model)
    getattr(knocked.policy, FILM).weight.zero_()
    getattr(knocked.policy, FILM).bias.zero_()
    without = predictions(knocked.policy, batches, cfg)
    doc = {
        'checkpoint': str(args.checkpoint),
        'step': manifest.get('step'),
        'samples': int(len(idx)),
        'film_weights': weights,
        'film_moves': {
            'mean_abs_tanh_scale': round(float(np.mean(moved['scale'])), 4),
            'mean_abs_shift': round(float(np.mean(moved['shift'])), 4),
            'mean_abs_x': round(float(np.mean(moved['x'])), 4),
        },
        'trained': summary(trained, keyframes),
        'film_knocked_out': summary(without, keyframes),
        'same_translation_cell': round(
            float(np.mean(np.isclose(trained['error_m'], without['error_m']))), 3
        ),
    }
    if args.knockout_out:
        # The original's card (what it was trained on), without its evaluations and with a note:
        # `evaluate` then knows its tasks, and nothing reads the original's figures as these.
        card, _ = read_checkpoint_card(args.checkpoint)
        if card is not None:
            card.evaluations = []
            card.notes.append(f'policy.proprio_skip (the FiLM) zeroed from {args.checkpoint}')
        extra = {'film_knockout': f'{args.checkpoint} with policy.proprio_skip zeroed'}
        save_checkpoint(args.knockout_out, knocked, cfg, step=int(manifest.get('step', 0)),
                        extra=extra, card=card)  # fmt: skip
        doc['knockout_checkpoint'] = args.knockout_out
    print(json.dumps(doc, indent=1))


if __name__ == '__main__':
    main()
