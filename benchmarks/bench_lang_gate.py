"""Benchmark what model.lang_gate costs at inference: the gated policy against its ungated twin.

The baseline is the same checkpoint's weights loaded into the model without the gate
(`lang_gate: false`, the gate's tensors left out), measured in the same process, alternating,
on one synthetic 50^3 observation (10 % of the cells occupied, random colours). Also times the
gate alone (its 1x1x1 conv, the contraction and the scaling of the observation). fp32, no
autograd. Prints one JSON object.

Usage: python benchmarks/bench_lang_gate.py [--checkpoint DIR] [--threads 1] [--repeats 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / 'ros2_ws/src/gnfactor_policy/checkpoints/sim50_push_buttons'


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--checkpoint', default=str(SHIPPED), help='a checkpoint with lang_gate on')
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()

    import numpy as np
    import torch

    from gnfactor_policy.checkpoint import read_checkpoint
    from gnfactor_policy.model import GNFactorPolicy, sentence_vector

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg, state, _ = read_checkpoint(args.checkpoint)
    if not cfg.model.lang_gate:
        raise SystemExit(f'{args.checkpoint}: model.lang_gate is off; nothing to compare')
    policy_state = {k[len('policy.') :]: v for k, v in state.items() if k.startswith('policy.')}
    width = cfg.language.width
    gated = GNFactorPolicy(cfg.model, width).eval()
    gated.load_state_dict(policy_state)
    plain = GNFactorPolicy(dataclasses.replace(cfg.model, lang_gate=False), width).eval()
    plain.load_state_dict({k: v for k, v in policy_state.items() if not k.startswith('lang_gate')})

    n = cfg.model.grid_size
    vox = torch.zeros(1, cfg.model.in_channels, n, n, n)
    occupied = torch.rand(n, n, n) > 0.9
    vox[0, :6, occupied] = torch.rand(6, int(occupied.sum())) * 2 - 1
    vox[0, 9, occupied] = 1.0
    vox[0, 6:9] = torch.stack(torch.meshgrid(*[torch.arange(n)] * 3, indexing='ij')) / n
    proprio, lang = torch.rand(1, 4), torch.randn(1, cfg.model.lang_tokens, width)

    def gate_alone() -> None:
        read = gated.lang_gate(sentence_vector(lang))
        gate = torch.tanh(torch.einsum('bk,bkxyz->bxyz', read, gated.lang_gate_code(vox)))
        _ = vox * (1.0 + gate[:, None] * gated.lang_gate_channels)

    timings = {'without gate (baseline)': [], 'with gate': [], 'gate alone': []}
    with torch.inference_mode():
        plain(vox, proprio, lang), gated(vox, proprio, lang)  # warm-up
        for _ in range(args.repeats):
            for name, run in (
                ('without gate (baseline)', lambda: plain(vox, proprio, lang)),
                ('with gate', lambda: gated(vox, proprio, lang)),
                ('gate alone', gate_alone),
            ):
                t0 = time.perf_counter()
                run()
                timings[name].append(1000.0 * (time.perf_counter() - t0))
    medians = {k: round(float(np.median(v)), 1) for k, v in timings.items()}
    print(
        json.dumps(
            {
                'checkpoint': args.checkpoint,
                'threads': args.threads,
                'repeats': args.repeats,
                'precision': 'fp32',
                'median_ms': medians,
                'overhead_percent': round(
                    100 * (medians['with gate'] / medians['without gate (baseline)'] - 1), 1
                ),
                'machine': {'cpu': platform.processor() or platform.machine()},
            },
            indent=1,
        )
    )


if __name__ == '__main__':
    main()
