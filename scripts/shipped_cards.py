"""Write the model card of the shipped open_drawer checkpoint from what docs/model.md recorded.

It was trained (2026-12-14) before `train` wrote cards, and its data and run were not kept, so
its card is rebuilt here from the recorded commands and results; what was not recorded is
listed under "unknown". The exact instructions come from the task registry. (The push_buttons
checkpoint shipped since 2026-12-22 carries the card `train` and `evaluate` wrote.)

Run: `. scripts/env.sh && python scripts/shipped_cards.py` (rewrites card.json and README.md in
ros2_ws/src/gnfactor_policy/checkpoints/sim50_open_drawer; then rebuild gnfactor_policy).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from gnfactor_policy.card import (
    DataSource,
    Evaluation,
    ModelCard,
    TaskData,
    config_sha256,
    write_card,
)
from gnfactor_policy.config import GNFactorConfig
from xarm_sim_bridge.tasks import get_task

ROOT = Path(__file__).resolve().parents[1] / 'ros2_ws/src/gnfactor_policy/checkpoints'
# The machine of both runs (docs/performance.md): the project's 2-core VM, no GPU.
MACHINE = {
    'cpu': 'Intel(R) Xeon(R) Processor',
    'cores': 2,
    'system': 'Linux x86_64 (the project VM)',
    'python': '3.11.7',
    'device': 'cpu',
    'torch': '2.13.0+cpu',
}
LANGUAGE = 'minilm:all-MiniLM-L6-v2'


def stats(mean: float, std: float, episodes: int, per_seed=()) -> dict:
    """Return an evaluate-style stats entry (per_seed empty where it was not recorded)."""
    return {'per_seed': list(per_seed), 'mean': mean, 'std': std, 'episodes': episodes}


def recorded_evaluations(directory: Path, reconstructed: Evaluation) -> list[Evaluation]:
    """Return the evaluations of the card in `directory` other than the reconstructed one."""
    from gnfactor_policy.card import read_card

    card = read_card(directory) if (directory / 'card.json').is_file() else None
    old = [] if card is None else card.evaluations
    return [e for e in old if (e.date, e.split, e.results) != (
        reconstructed.date, reconstructed.split, reconstructed.results
    )]  # fmt: skip


def card_for(
    name: str,
    task: str,
    variations: list[int],
    demonstrations: int,
    collect: dict,
    training: dict,
    evaluation: Evaluation,
    unknown: list[str],
    notes: list[str],
) -> ModelCard:
    """Return the card of checkpoints/<name> (model_sha256 and config from its own files)."""
    d = ROOT / name
    manifest = json.loads((d / 'manifest.json').read_text())
    cfg = GNFactorConfig.from_yaml(d / 'config.yaml')
    t = get_task(task)
    source = DataSource('collect', collect.pop('out'), demonstrations, collect)
    data = TaskData(
        task=task,
        variations=variations,
        instructions=sorted(t.instruction(v) for v in variations),
        demonstrations=demonstrations,
        seeds=[],
        sources=[source.label()],
    )
    return ModelCard(
        model_sha256=manifest['model_sha256'],
        config={'name': cfg.name, 'sha256': config_sha256(cfg.to_dict())},
        training={
            'steps': manifest['step'],
            'machine': MACHINE,
            'language_encoder': LANGUAGE,
            'feature_loss': False,  # teacher.kind none: RGB reconstruction only
            **training,
        },
        data={
            'episodes': demonstrations,
            'tasks': [asdict(data)],
            'sources': [asdict(source)],
        },
        # The reconstructed evaluation, then every one `evaluate --record-card` added since
        # (the test-layout runs of 2026-12-21): rebuilding a card keeps them.
        evaluations=[evaluation] + recorded_evaluations(d, evaluation),
        unknown=unknown,
        notes=notes
        + ['Card rebuilt on 2026-12-20 by scripts/shipped_cards.py from docs/model.md.'],
    )


def open_drawer() -> ModelCard:
    """sim50_open_drawer: docs/model.md, "The open_drawer checkpoint"."""
    summary = {
        'open_drawer': {
            'all': stats(27.16, 7.0, 81),
            'variations': {
                '0': {'instruction': 'open the bottom drawer', **stats(44.44, 9.1, 27)},
                '1': {'instruction': 'open the middle drawer', **stats(0.0, 0.0, 27)},
                '2': {'instruction': 'open the top drawer', **stats(37.04, 13.9, 27)},
            },
        }
    }
    ev = Evaluation(
        date='2026-12-14',
        tasks=['open_drawer'],
        seeds=3,
        episodes_per_variation_and_seed=9,
        seed_ranges=[[100000, 100008], [101000, 101008], [102000, 102008]],
        summary=summary,
        split='validation',
        keyframe_budget=8,
        results='eval/sim50/results.json (not kept; act translation_refinement 2)',
    )
    return card_for(
        'sim50_open_drawer',
        'open_drawer',
        [0, 1, 2],
        58,
        {
            'out': 'data/open_drawer_60',
            'task': 'open_drawer',
            'variations': [0, 1, 2],
            'seed': 0,
            'requested': 60,
            'replaced': 0,
            'failed': 2,
            'nerf_views': 8,
            'approach_noise': 0.0,
            'complete': True,
        },
        {
            'wall_seconds': 42 * 60,
            'command': 'ros2 run gnfactor_policy train --config sim50 --data '
            'data/open_drawer_60 --out runs/sim50_open_drawer --threads 2 (stopped after the '
            'step-3000 checkpoint of the 5000-step schedule)',
            'date': '2026-12-14',
        },
        ev,
        [
            'the demonstrations per variation and their layout seeds: collect gave episode i '
            'variation i % 3 and layout seed i (0-59); two expert failures were discarded '
            '(--max-replacements 0), and which two was not recorded',
            "the evaluation's per-seed rates (only the means and stds were recorded)",
        ],
        [
            'The evaluation is marked validation: the shipped step (3000, against 4000 at '
            '11.1 %) and translation_refinement 2 were chosen on these same layouts.',
            'Trained with the cosine schedule of 5000 steps and stopped at 3000 (lr still '
            '1.2e-3 of 3e-3).',
        ],
    )


def main() -> None:
    """Write the open_drawer checkpoint's card."""
    print(write_card(ROOT / 'sim50_open_drawer', open_drawer()))


if __name__ == '__main__':
    main()
