"""Whether a checkpoint reads its instruction or recalls a scene's answer (JSON).

Two modes: push_buttons scene pairs (the default), and `--per-task` for any cache.

Each pair of a pooled demonstration and its counterpart (`collect --counterpart`: the same scene,
the other colour named) gives one scene with two named buttons, A (the pooled instruction's) and
B (the counterpart's). The checkpoint sees the scene's first observation (no augmentation, the
cached sample of the first keyframe) once with each instruction, and its first keyframe (the
argmax cell, link_base, m) is matched to the nearer of A and B in x-y, or to neither when both are
more than 3 cm away. Reading the words sends "A" to A and "B" to B; a policy that does not read
them sends both to the same button (then A's named count mirrors B's other count). The JSON also
gives how far the instruction moves the translation logits at all (`max_logit_change`, per
scene the largest change over the cells; float noise, ~1e-5, means the words are not read), how
much of the translation probability it moves (`target_shift`, the total-variation distance of
the two distributions: a change of the logits that keeps every cell's share is no change) and
the share of the perceiver's cross-attention on the language tokens (`language_attention_share`).

`--per-task` works on any sample cache (a multi-task one: no counterparts needed). Each
episode's first observation is seen under its own instruction and under every other instruction
of its task that the cache holds, and the first keyframe's argmax cell (xyz, link_base, m) is
compared with the demonstration's: `own_hit` counts scenes whose own instruction lands within
3 cm of it, `other_same` the (scene, other instruction) cases that land there too, i.e. the same
answer whatever is asked. A task whose variations share their first keyframe (sweep_to_dustpan's
broom) has other_same near own_hit by design; elsewhere other_same near own_hit means the words
are not read.

For a checkpoint trained on the pooled half only, the A instruction is its training sample and
the B one a scene it knows with words it never saw with it. The cache must hold both halves:
`train --data POOLED COUNTERPART` builds one.

  . scripts/env.sh && python scripts/language_probe.py --checkpoint CKPT \
      --data RUN/sample_cache --threads 1 [--per-task]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from gnfactor_episodes.collection_index import read_collection_index
from gnfactor_policy.action import index_to_position, unflatten_index
from gnfactor_policy.checkpoint import load_model
from gnfactor_policy.data import SampleCache
from gnfactor_policy.inspect_model import instruction_sensitivity, logits_sensitivity
from gnfactor_policy.language import build_language_encoder
from gnfactor_policy.train import instructions_to_compare, perception_voxelizer

# m: in x-y for the scene pairs (a button cap is 4 cm wide, the buttons are >= 11 cm apart),
# in xyz for --per-task
TOLERANCE = 0.03


def first_samples(cache: SampleCache) -> dict:
    """(layout seed, 'pooled' | 'counterpart') -> index of the episode's first kf-0 sample."""
    out, runs = {}, {}
    kfs = cache.keyframe_numbers()
    for idx, (shard, _) in enumerate(cache.index):  # a shard's samples in camera-frame order
        episode = cache._meta[shard]['episode']
        run = Path(episode['bag']).parent  # the collection's index.json says which half it is
        if run not in runs:
            runs[run] = read_collection_index(run / 'index.json').counterpart
        kind = 'counterpart' if runs[run] else 'pooled'
        if kfs[idx] == 0:
            out.setdefault((int(episode['seed']), kind), idx)
    return out


@torch.no_grad()
def trans_logits(model, sample, lang: torch.Tensor) -> torch.Tensor:
    """Return the translation logits [X*Y*Z] for one sample and instruction."""
    out = model(torch.from_numpy(sample.voxels)[None], torch.from_numpy(sample.proprio)[None], lang)
    return out['trans'].flatten()


def language_attention(cross, seen: dict, lang_tokens: int) -> float:
    """Share of the perceiver's cross-attention that the latents put on the language tokens.

    The encoder cross-attention is the only way the language tokens reach the latents (the
    decoder's language outputs are dropped); the mean over latents and heads of the softmax mass
    on the first `lang_tokens` context tokens, recomputed from the layer's own projections and
    the inputs `seen` (x, ctx) it got in the forward pass just run.
    """
    attn = cross.attn
    x, ctx = cross.norm(seen['x']), cross.norm_context(seen['ctx'])
    q = attn.to_q(x).view(1, x.shape[1], attn.heads, -1).transpose(1, 2)
    k = attn.to_kv(ctx).view(1, ctx.shape[1], 2, attn.heads, -1).permute(2, 0, 3, 1, 4)[0]
    weights = torch.softmax(q @ k.transpose(-1, -2) / q.shape[-1] ** 0.5, -1)
    return float(weights[..., :lang_tokens].sum(-1).mean())


def cell_xyz(flat_index: int, cfg) -> np.ndarray:
    """Return the centre of a translation cell (x, y, z; m, link_base)."""
    cell = unflatten_index(np.array([flat_index]), cfg.model.grid_size)
    return index_to_position(cell, cfg.model.scene_bounds, cfg.model.grid_size)[0]


def per_task(model, cfg, encoder, cache: SampleCache) -> dict:
    """Per task: does the first keyframe follow the instruction (module docstring, --per-task)."""
    kfs, infos = cache.keyframe_numbers(), cache.episode_infos()
    firsts, seen = [], set()
    for idx, (shard, _) in enumerate(cache.index):
        if kfs[idx] == 0 and shard not in seen:
            seen.add(shard)
            firsts.append(idx)
    encoded: dict = {}
    rows: dict = {}
    for idx in firsts:
        sample = cache[idx]
        langs = instructions_to_compare(infos, sample.instruction)
        for text in langs:
            if text not in encoded:
                encoded[text] = encoder.encode([text])
        task = next(e.get('task') for e in infos if e.get('instruction') == sample.instruction)
        row = rows.setdefault(
            task, {'scenes': 0, 'own_hit': 0, 'other': 0, 'other_same': 0, 'shift': []}
        )
        logits = [trans_logits(model, sample, encoded[t]) for t in langs]
        hits = [
            float(np.linalg.norm(cell_xyz(int(x.argmax()), cfg) - sample.position)) <= TOLERANCE
            for x in logits
        ]
        row['scenes'] += 1
        row['own_hit'] += hits[0]
        row['other'] += len(hits) - 1
        row['other_same'] += sum(hits[1:])
        if len(langs) > 1:
            row['shift'].append(logits_sensitivity([x[None] for x in logits]).target_shift)
    for row in rows.values():
        shift = row.pop('shift')
        row['target_shift_median'] = float(np.median(shift)) if shift else None
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument(
        '--data',
        required=True,
        help='a sample cache (both halves, pooled and counterpart, without --per-task)',
    )
    ap.add_argument('--threads', type=int, default=0)
    ap.add_argument(
        '--per-task', action='store_true', help='any cache: each task against its own instructions'
    )
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, cfg, _ = load_model(args.checkpoint)
    model.eval()
    encoder = build_language_encoder(cfg.language)
    cache = SampleCache(args.data, cfg, perception_voxelizer(cfg), augment=False)
    if args.per_task:
        tasks = per_task(model, cfg, encoder, cache)
        print(json.dumps({'checkpoint': args.checkpoint, 'tolerance_m': TOLERANCE,
                          'tasks': tasks}, indent=1))  # fmt: skip
        return
    firsts = first_samples(cache)
    seeds = sorted(s for s, kind in firsts if kind == 'pooled' and (s, 'counterpart') in firsts)
    if not seeds:
        raise SystemExit(f'{args.data}: no pooled episode has its counterpart in the cache')
    counts = {'A': Counter(), 'B': Counter()}
    logit_change = []  # max |logit(A) - logit(B)| over the cells, per scene
    target_shift = []  # total-variation distance of the two translation distributions, per scene
    attention = []  # the latents' cross-attention share on the language tokens, per scene
    for seed in seeds:
        a, b = cache[firsts[(seed, 'pooled')]], cache[firsts[(seed, 'counterpart')]]
        targets = {'A': a.position[:2], 'B': b.position[:2]}
        langs = {name: encoder.encode([s.instruction]) for name, s in (('A', a), ('B', b))}
        for name in langs:  # the same scene (b's first camera frame) under each instruction
            xy = cell_xyz(int(trans_logits(model, b, langs[name]).argmax()), cfg)[:2]
            dist = {k: float(np.linalg.norm(xy - t)) for k, t in targets.items()}
            near = min(dist, key=dist.get)
            counts[name]['named' if near == name else 'other'] += dist[near] <= TOLERANCE
            counts[name]['neither'] += dist[near] > TOLERANCE
        vox, pro = torch.from_numpy(b.voxels)[None], torch.from_numpy(b.proprio)[None]
        seen = {}
        cross = model.policy.perceiver.cross_attn
        hook = cross.register_forward_pre_hook(lambda _m, args: seen.update(x=args[0], ctx=args[1]))
        try:  # the check before shipping; `seen` keeps its last (B) forward pass's inputs
            sens = instruction_sensitivity(model, vox, pro, [langs['A'], langs['B']])
        finally:
            hook.remove()
        logit_change.append(sens.logit_change)
        target_shift.append(sens.target_shift)
        with torch.no_grad():
            attention.append(language_attention(cross, seen, cfg.model.lang_tokens))
    n = len(seeds)
    print(
        json.dumps(
            {
                'checkpoint': args.checkpoint,
                'scenes': n,
                'tolerance_m': TOLERANCE,
                **{
                    f'{name}_instruction': {
                        k: counts[name][k] for k in ('named', 'other', 'neither')
                    }
                    for name in counts
                },
                'named_percent': {k: round(100 * counts[k]['named'] / n, 1) for k in counts},
                # How much the instruction moves the translation logits at all (0: not at all).
                'max_logit_change': {
                    'median': float(np.median(logit_change)),
                    'max': float(np.max(logit_change)),
                },
                # How much of the translation probability the instruction moves (0..1).
                'target_shift': {
                    'median': float(np.median(target_shift)),
                    'max': float(np.max(target_shift)),
                },
                # The 77 of 1077 tokens would get 0.0715 of the mass under uniform attention.
                'language_attention_share': {
                    'median': float(np.median(attention)),
                    'max': float(np.max(attention)),
                },
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
