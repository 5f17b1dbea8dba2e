"""compare_evaluations: two evaluate runs paired by layout, and whether they really differ (no ROS).

Two checkpoints evaluated on the same layouts (task, variation, layout seed) succeed or fail on
each; the episodes where exactly one succeeds decide between them. The exact McNemar test
(a two-sided binomial test of those discordant episodes at p = 1/2) says how often a difference
at least that large comes from the draw of layouts alone. That is what a choice between two
candidates on validation layouts needs, and what 84 episodes 5 points apart rarely pass.

    compare_evaluations A/results.json B/results.json   # or the two evaluate --out directories

prints one JSON object: the pairs, each side's success count and rate, `both`, `only_a`,
`only_b`, `neither`, `mcnemar_p`, and `failures` of each side by final state where the task
records one (push_buttons: the colours pressed). Exit 2 when a file is not an evaluate result or
the two runs share no layout; layouts only one run has are counted in `unpaired` and left out.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Mapping, Sequence

from scipy.stats import binomtest

RESULTS_NAME = 'results.json'

Layout = tuple[str, int, int]  # task, variation, layout seed


class ResultsError(ValueError):
    """A file that is not an evaluate results.json; the message names it and says why."""


def read_results(path: str | Path) -> dict:
    """Return the evaluate results of `path` (results.json or its directory); ResultsError."""
    p = Path(path)
    if p.is_dir():
        p = p / RESULTS_NAME
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f'{p}: not a readable evaluate results file ({exc})') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('episodes'), list):
        raise ResultsError(f'{p}: no "episodes" list (not an evaluate results.json)')
    for i, e in enumerate(doc['episodes']):
        if not isinstance(e, dict) or not {'task', 'variation', 'seed', 'success'} <= set(e):
            raise ResultsError(f'{p}: episode {i} lacks task, variation, seed or success')
    return doc


def _layout(e: Mapping) -> Layout:
    return str(e['task']), int(e['variation']), int(e['seed'])


def last_per_layout(episodes: Sequence[Mapping]) -> dict[Layout, Mapping]:
    """Return the episode of each layout (task, variation, seed); one run twice: its last."""
    return {_layout(e): e for e in episodes}


def outcomes(episodes: Sequence[Mapping]) -> dict[Layout, bool]:
    """Return the success per layout (see last_per_layout)."""
    return {k: bool(e['success']) for k, e in last_per_layout(episodes).items()}


def _named_words(episodes: Sequence[Mapping]) -> set[str]:
    """Return the words of the episodes' instructions (their colours are the trained ones)."""
    return {w for e in episodes for w in str(e.get('instruction', '')).replace(',', ' ').split()}


def failure_kinds(episodes: Sequence[Mapping], trained: set[str] | None = None) -> dict[str, int]:
    """Failed episodes by what they did, for the tasks whose final state names it.

    push_buttons / push_d: `nothing` (no cap counted as pressed), `trained colour` (only colours
    some evaluated instruction of the run names: the confusion between instructions), `other
    colour`; other tasks: `failed`. `trained`: the colours that count as trained (default: those
    the run's instructions name).
    """
    if trained is None:
        trained = _named_words(episodes)
    kinds: Counter[str] = Counter()
    for e in episodes:
        if e['success']:
            continue
        pressed = (e.get('final_state') or {}).get('pressed')
        if pressed is None:
            kinds['failed'] += 1
        elif not pressed:
            kinds['nothing'] += 1
        elif all(c in trained for c in pressed):
            kinds['trained colour'] += 1
        else:
            kinds['other colour'] += 1
    return dict(sorted(kinds.items()))


def compare(a: Sequence[Mapping], b: Sequence[Mapping]) -> dict:
    """Pair the episodes of two runs by layout; counts and the exact McNemar p (two-sided).

    ValueError when the runs share no layout.
    """
    oa, ob = outcomes(a), outcomes(b)
    shared = sorted(set(oa) & set(ob))
    if not shared:
        raise ValueError('the two runs share no layout (task, variation, layout seed)')
    cells = Counter((oa[k], ob[k]) for k in shared)
    only_a, only_b = cells[(True, False)], cells[(False, True)]
    discordant = only_a + only_b
    p = binomtest(only_a, discordant, 0.5).pvalue if discordant else 1.0
    n = len(shared)
    colours = _named_words(list(a) + list(b))  # the same "trained" set for both sides
    # The same episodes the counts pair: one per shared layout, so failures add up to them.
    paired_a, paired_b = ([last_per_layout(run)[k] for k in shared] for run in (a, b))
    return {
        'pairs': n,
        'unpaired': len(set(oa) ^ set(ob)),
        'a_success': cells[(True, True)] + only_a,
        'b_success': cells[(True, True)] + only_b,
        'a_rate_percent': round(100 * (cells[(True, True)] + only_a) / n, 1),
        'b_rate_percent': round(100 * (cells[(True, True)] + only_b) / n, 1),
        'both': cells[(True, True)],
        'only_a': only_a,
        'only_b': only_b,
        'neither': cells[(False, False)],
        'mcnemar_p': round(float(p), 4),
        'failures': {
            'a': failure_kinds(paired_a, colours),
            'b': failure_kinds(paired_b, colours),
        },
    }


def main(argv: list[str] | None = None) -> int:
    """Print the comparison as JSON; 0, or 2 on a file that is not a result or no shared layout."""
    ap = argparse.ArgumentParser(prog='compare_evaluations', description=__doc__.splitlines()[0])
    ap.add_argument('a', help="evaluate's results.json (or its --out directory), run A")
    ap.add_argument('b', help='the same for run B, on the same layouts')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        ra, rb = read_results(args.a), read_results(args.b)
        doc = compare(ra['episodes'], rb['episodes'])
    except (ResultsError, ValueError) as exc:
        print(f'compare_evaluations: error: {exc}', file=sys.stderr)
        return 2
    print(json.dumps({'a': str(args.a), 'b': str(args.b), **doc}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
