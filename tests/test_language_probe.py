"""scripts/language_probe.py --per-task: its counts on a small cache of two tasks.

The policy's translation head is replaced by two stand-ins whose answer is known (one that goes
to the demonstration's first keyframe only under the scene's own instruction, one that goes
there whatever is asked), so the counts and the target shift the probe reports can be checked;
the model it gets is a real, randomly initialised tiny one.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'gnfactor_policy' / 'test'))

from gnfactor_policy.action import flat_index, position_to_index  # noqa: E402
from gnfactor_policy.config import GNFactorConfig  # noqa: E402
from gnfactor_policy.data import SampleCache, build_cache  # noqa: E402
from gnfactor_policy.language import build_language_encoder  # noqa: E402
from gnfactor_policy.model import GNFactorModel  # noqa: E402
from gnfactor_policy.train import perception_voxelizer  # noqa: E402

from synthetic import synthetic_episode  # noqa: E402

# (task, variation, instruction) of each cached episode: lift has two instructions, push one.
EPISODES = [
    ('lift', 0, 'lift the red block'),
    ('lift', 1, 'lift the blue block'),
    ('lift', 0, 'lift the red block'),
    ('push', 0, 'push the button'),
]


@pytest.fixture(scope='module')
def setup(tmp_path_factory):
    spec = importlib.util.spec_from_file_location('probe', ROOT / 'scripts' / 'language_probe.py')
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    cfg = GNFactorConfig.from_yaml('tiny')
    eps = []
    for seed, (task, variation, text) in enumerate(EPISODES):
        ep = synthetic_episode(seed=seed, instruction=text)
        ep.info = {'task': task, 'variation': variation, 'seed': seed, 'bag': f'/bags/ep{seed}'}
        eps.append(ep)
    cache_dir = tmp_path_factory.mktemp('probe') / 'cache'
    build_cache(eps, str(cache_dir), cfg, progress=False)
    cache = SampleCache(str(cache_dir), cfg, perception_voxelizer(cfg), augment=False)
    torch.manual_seed(0)
    model = GNFactorModel(cfg).policy.eval()
    return probe, cfg, cache, model, build_language_encoder(cfg.language)


def _head(probe, cfg, encoder, reads: bool):
    """Return a translation head: one-hot at the first keyframe (own words only if `reads`)."""

    def trans_logits(_model, sample, lang):
        n = cfg.model.grid_size
        cell = position_to_index(sample.position[None], cfg.model.scene_bounds, n)
        at = int(flat_index(cell, n)[0])
        own = torch.equal(lang, encoder.encode([sample.instruction]))
        logits = torch.zeros(n**3)
        logits[at if own or not reads else (at + n * n * (n // 2)) % n**3] = 10.0
        return logits

    return trans_logits


def _half_diagonal(cfg) -> float:
    """Return half a translation cell's diagonal (m): a position's farthest from its centre."""
    lo, hi = np.asarray(cfg.model.scene_bounds[:3]), np.asarray(cfg.model.scene_bounds[3:])
    return float(np.linalg.norm((hi - lo) / cfg.model.grid_size) / 2)


@pytest.mark.parametrize('reads', [True, False])
def test_per_task_counts_hits_under_the_own_and_the_other_instructions(setup, monkeypatch, reads):
    probe, cfg, cache, model, encoder = setup
    monkeypatch.setattr(probe, 'trans_logits', _head(probe, cfg, encoder, reads))
    # The tiny grid's cells are 5 cm: a hit is the target's own cell, half a diagonal away.
    monkeypatch.setattr(probe, 'TOLERANCE', _half_diagonal(cfg) + 1e-6)
    rows = probe.per_task(model, cfg, encoder, cache)
    assert sorted(rows) == ['lift', 'push']
    lift, push = rows['lift'], rows['push']
    # Every scene's own instruction lands on its keyframe; each lift scene has one other
    # instruction, which lands there too only for the head that does not read.
    assert (lift['scenes'], lift['own_hit'], lift['other']) == (3, 3, 3)
    assert lift['other_same'] == (0 if reads else 3)
    assert (push['scenes'], push['own_hit'], push['other'], push['other_same']) == (1, 1, 0, 0)
    # The shift is the stand-in head's: most of the probability moves for the one that reads,
    # none for the other; push has no other instruction to compare.
    assert 0.0 <= lift['target_shift_median'] <= 1.0
    assert (lift['target_shift_median'] > 0.5) == reads
    assert push['target_shift_median'] is None


def test_per_task_misses_a_target_more_than_the_tolerance_away(setup, monkeypatch):
    probe, cfg, cache, model, encoder = setup

    def far(_model, sample, lang):  # 5 cells along x: farther than any tolerance used here
        n = cfg.model.grid_size
        cell = position_to_index(sample.position[None], cfg.model.scene_bounds, n)
        cell[0, 0] = (cell[0, 0] + 5) % n
        logits = torch.zeros(n**3)
        logits[int(flat_index(cell, n)[0])] = 1.0
        return logits

    monkeypatch.setattr(probe, 'TOLERANCE', _half_diagonal(cfg) + 1e-6)
    lo, hi = np.asarray(cfg.model.scene_bounds[:3]), np.asarray(cfg.model.scene_bounds[3:])
    assert 5 * (hi - lo)[0] / cfg.model.grid_size > 2 * probe.TOLERANCE
    monkeypatch.setattr(probe, 'trans_logits', far)
    rows = probe.per_task(model, cfg, encoder, cache)
    assert rows['lift']['own_hit'] == 0 and rows['lift']['other_same'] == 0
