"""`ros2 run gnfactor_bringup demo`: the main job, one policy episode in simulation, headless.

Runs the full graph, each node its own process: `sim` (128x128 camera, faster than real time),
`voxelizer`, `act` with a checkpoint that ships in gnfactor_policy (trained by this project's
`train` on demonstrations from its `collect`: docs/model.md, "The shipped checkpoint") and
`trajectory`. `--task T` takes the installed checkpoint whose model card lists T (a single-task
one first; `--multitask`: the one trained on the most tasks). Prints every keyframe the policy
emits and the episode's outcome, and writes a GIF of the camera stream, results.json and
results.md under --out. This is `evaluate --agent policy` with one episode; use `evaluate` for
success rates.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from .evaluate_command import checkpoint_card
from .evaluate_command import main as evaluate_main
from .graph import GraphError, checkpoint_for_task
from .sim_workers import UsageError

# task -> the demo's variation and layout seed, where one was picked. 100000 is the first
# validation layout (never a demonstration); other tasks: their first trained variation there.
SHIPPED = {'push_buttons': (1, 100000), 'open_drawer': (0, 7)}
SHIPPED_TASK = 'push_buttons'
DEFAULT_SEED = 100000


def main(argv=None) -> int:
    """One episode of the shipped policy; exit code 0 when it ran (success or not)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--task', default=SHIPPED_TASK, help='task (an installed checkpoint must list it)'
    )
    parser.add_argument(
        '--multitask',
        action='store_true',
        help='use the installed checkpoint trained on the most tasks, not a single-task one',
    )
    parser.add_argument(
        '--variation',
        type=int,
        default=None,
        help="default: the shipped checkpoint's demo variation (else 0)",
    )
    parser.add_argument(
        '--seed',
        type=int,
        default=None,
        help=f"layout seed of the episode (default: the shipped task's, else {DEFAULT_SEED})",
    )
    parser.add_argument('--checkpoint', default=None, help='default: the shipped checkpoint')
    parser.add_argument('--out', default=None, help='default: out/demo/<UTC time>')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.multitask and args.checkpoint:
        parser.error('--multitask picks an installed checkpoint: give it or --checkpoint')
    if args.checkpoint:
        checkpoint = Path(args.checkpoint)
    else:
        try:
            checkpoint = checkpoint_for_task(args.task, args.multitask)
        except GraphError as exc:
            parser.error(f'{exc}: give --checkpoint')
    try:
        card = checkpoint_card(checkpoint)
    except UsageError as exc:
        parser.error(str(exc))
    trained = {t.task: t for t in card.trained_tasks()} if card is not None else {}
    if card is None:
        print(
            f'demo: warning: checkpoint {checkpoint} has no model card: which tasks it was '
            f'trained on is unknown'
        )
    elif args.task not in trained:
        parser.error(
            f'checkpoint {checkpoint} was not trained on {args.task!r}; its model card lists '
            f'{sorted(trained)} (ros2 run gnfactor_policy inspect --checkpoint {checkpoint})'
        )
    variation, seed = SHIPPED.get(args.task, (0, DEFAULT_SEED))
    if args.task not in SHIPPED and trained.get(args.task) and trained[args.task].variations:
        variation = trained[args.task].variations[0]
    args.variation = variation if args.variation is None else args.variation
    args.seed = seed if args.seed is None else args.seed
    if args.task in trained and args.variation not in trained[args.task].variations:
        print(
            f'demo: warning: variation {args.variation} of {args.task} is not among the trained '
            f'ones {trained[args.task].variations}'
        )
    out = (
        Path(args.out)
        if args.out
        else Path(
            'out', 'demo', datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%S')
        )
    )
    print(
        f'demo: {args.task} variation {args.variation}, seed {args.seed}, checkpoint {checkpoint}'
    )
    if card is not None:
        from gnfactor_policy.card import summary

        print(f'demo: model card: {summary(card)}')
    code = evaluate_main(
        [
            '--task',
            args.task,
            '--variations',
            str(args.variation),
            '--episodes',
            '1',
            '--seeds',
            '1',
            '--seed',
            str(args.seed),
            '--agent',
            'policy',
            '--checkpoint',
            str(checkpoint),
            '--gif',
            '--verbose',
            '--out',
            str(out),
        ]
    )
    results = out / 'results.json'
    if results.is_file():
        for e in json.loads(results.read_text())['episodes']:
            print(
                f'episode outcome: {"SUCCESS" if e["success"] else "FAILURE"} '
                f'({e["instruction"]!r}, ended by {e["end"]}, {e["wall_seconds"]:.0f} s wall, '
                f'{e["sim_seconds"]:.0f} s simulated)'
            )
    gifs = sorted((out / 'gifs').glob('*.gif')) if (out / 'gifs').is_dir() else []
    if gifs:
        print(f'GIF of the episode: {gifs[0]}')
    print(f'results: {out / "results.md"}')
    return code


if __name__ == '__main__':
    sys.exit(main())
