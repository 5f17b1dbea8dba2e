"""Diagnostic of 2026-12-25 (docs/model.md, "Configs"): can an instruction route alone learn.

Each step is one probe scene pair (`scripts/language_probe.py`): the counterpart's first observation
under both instructions, both first-keyframe targets; the first 120 pairs train, the last 40 are
held out, and "named" is the share of (scene, instruction) whose argmax lies within 3 cm (x-y) of
the named button. Modes (plain Adam, the policy in training mode):
  gate   an input gate written out by hand (what became ModelConfig.lang_gate), fitted alone
         onto the frozen checkpoint;
  route  the checkpoint's own route layers (lang_match, lang_film, lang_latents) fitted alone;
  all    every weight of the checkpoint.
Needs the pooled + counterpart sample cache at runs/push160pool_cp_match/sample_cache
(`train --data POOLED COUNTERPART` builds it). From the project root after `. scripts/env.sh`:
  python carried_runs/push_buttons_pool160/language_probe/route_fit_diagnostic.py \
    CHECKPOINT STEPS LR gate|route|all
The 2026-12-25 runs: `SHIPPED 360 0.003 gate` (47.5 % -> 100 % held out) and
`LANG_MATCH_STEP_4000 300 0.003 route` (46.3 % -> 46.3 %).
"""

import sys
import time

import numpy as np
import torch
from torch import nn

sys.path.insert(0, 'scripts')
from language_probe import cell_xy, first_samples

from gnfactor_policy.checkpoint import load_model
from gnfactor_policy.data import SampleCache
from gnfactor_policy.language import build_language_encoder
from gnfactor_policy.model import sentence_vector
from gnfactor_policy.train import perception_voxelizer

torch.set_num_threads(2)
torch.manual_seed(0)
ck, steps, lr, mode = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
model, cfg, _ = load_model(ck)
pol = model.policy
enc = build_language_encoder(cfg.language)
cache = SampleCache(
    'runs/push160pool_cp_match/sample_cache', cfg, perception_voxelizer(cfg), augment=False
)
f = first_samples(cache)
seeds = sorted(s for s, k in f if k == 'pooled' and (s, 'counterpart') in f)
train_s, test_s = seeds[:120], seeds[120:]
n = cfg.model.grid_size
pairs = {s: (cache[f[(s, 'pooled')]], cache[f[(s, 'counterpart')]]) for s in seeds}
langs = {}

for name, p in pol.named_parameters():
    p.requires_grad_(mode == 'all' or (mode == 'route' and name.startswith('lang_')))
params = [p for p in pol.parameters() if p.requires_grad]
state = {}
if mode == 'gate':  # 16-channel voxel code, read by the sentence; not the index channels 6-8
    code = nn.Sequential(nn.Conv3d(10, 16, 1), nn.LeakyReLU(0.02))
    read = nn.Linear(384, 16)
    nn.init.zeros_(read.weight)
    nn.init.zeros_(read.bias)
    feat = torch.tensor([1, 1, 1, 1, 1, 1, 0, 0, 0, 1.0])[None, :, None, None, None]
    encoder = pol.encoder.forward

    def gated(x):
        s = torch.einsum('bk,bkxyz->bxyz', read(state['sentence']), code(x))[:, None]
        return encoder(x * (feat * (1 + torch.tanh(s)) + (1 - feat)))

    pol.encoder.forward = gated
    params = list(code.parameters()) + list(read.parameters())
opt = torch.optim.Adam(params, lr=lr)


def run(vox, pro, lang):
    state['sentence'] = sentence_vector(lang)
    return pol(vox, pro, lang)


def encode(text):
    if text not in langs:
        langs[text] = enc.encode([text])
    return langs[text]


def target_cell(sample):
    i = sample.target.trans_index
    return int((i[0] * n + i[1]) * n + i[2])


def named_share(scenes):
    pol.eval()
    named = 0
    with torch.no_grad():
        for s in scenes:
            a, b = pairs[s]
            for asked in (a, b):
                vox, pro = torch.from_numpy(b.voxels)[None], torch.from_numpy(b.proprio)[None]
                out = run(vox, pro, encode(asked.instruction))
                xy = cell_xy(int(out['trans'].flatten().argmax()), cfg)
                d = {x is asked: np.linalg.norm(xy - x.position[:2]) for x in (a, b)}
                named += min(d, key=d.get) and min(d.values()) < 0.03
    return named / (2 * len(scenes))


print('before: held-out', named_share(test_s), flush=True)
t0, losses = time.time(), []
for step in range(steps):
    pol.train()
    a, b = pairs[train_s[step % len(train_s)]]
    vox = torch.from_numpy(np.stack([b.voxels, b.voxels]))
    pro = torch.from_numpy(np.stack([b.proprio, b.proprio]))
    lang = torch.cat([encode(a.instruction), encode(b.instruction)])
    target = torch.tensor([target_cell(a), target_cell(b)])
    loss = torch.nn.functional.cross_entropy(run(vox, pro, lang)['trans'].flatten(1), target)
    opt.zero_grad()
    loss.backward()
    opt.step()
    losses.append(loss.item())
    if step % 60 == 59:
        print(step, round(float(np.mean(losses[-60:])), 3), round(time.time() - t0), flush=True)
print('after: train', named_share(train_s[:40]), 'held-out', named_share(test_s), flush=True)
