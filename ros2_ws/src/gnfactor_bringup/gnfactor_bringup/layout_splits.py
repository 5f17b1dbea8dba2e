"""Layout seed ranges: which simulated layouts train a policy, choose its settings, report it.

A layout seed decides a task episode's object placement (xarm_sim_bridge.tasks). The ranges:

- `train`: [0, 100000), the demonstrations (`collect --seed`, refused outside it);
- `validation`: [100000, 200000), where checkpoints, steps and settings are chosen
  (`evaluate --split validation`, evaluate's default first seed);
- `test`: [200000, 300000), only for the figures reported after every choice was made
  (`evaluate --split test`); no choice may look at them.

No ROS here: collect and evaluate check their plans against these before anything runs.
"""

from __future__ import annotations

from typing import Iterable

SPLITS: dict[str, tuple[int, int]] = {
    'train': (0, 100_000),
    'validation': (100_000, 200_000),
    'test': (200_000, 300_000),
}


def split_of(seed: int) -> str:
    """Return the split a layout seed belongs to ('train', 'validation', 'test' or 'other')."""
    for name, (low, high) in SPLITS.items():
        if low <= seed < high:
            return name
    return 'other'


def splits_of(seeds: Iterable[int]) -> list[str]:
    """Return the distinct splits of some layout seeds, in SPLITS order ('other' last)."""
    found = {split_of(int(s)) for s in seeds}
    return [name for name in (*SPLITS, 'other') if name in found]


def check_split(split: str, seeds: Iterable[int], what: str) -> None:
    """Raise ValueError naming the range when a layout seed of `what` lies outside `split`."""
    low, high = SPLITS[split]
    seeds = [int(s) for s in seeds]
    outside = sorted(s for s in seeds if not low <= s < high)
    if outside:
        raise ValueError(
            f'{what}: layout seeds {outside[0]}..{outside[-1]} ({len(outside)} of {len(seeds)}) '
            f'are outside the {split} range [{low}, {high}) (gnfactor_bringup.layout_splits)'
        )
