"""`ros2 run gnfactor_bringup graph NAME [key:=value ...]`: start a graph without `ros2 launch`.

The pip-only counterpart of `ros2 launch gnfactor_bringup NAME.launch.py key:=value`: the same
description (gnfactor_bringup.graph), each node its own process, all stopped together on Ctrl-C
or when one of them exits. `--list` shows the graphs and their arguments, `--print` the command
of every node without starting anything. Upstream launch files (xarm_ros2, realsense2_camera)
need `ros2 launch`: for the robot graphs start them yourself (the commands are printed) and
pass launch_drivers:=false.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import threading
from typing import Sequence

from .graph import GRAPHS, GraphError, build
from .process_graph import ProcessGraph


def parse_assignments(items: Sequence[str]) -> dict[str, str]:
    """['key:=value', ...] -> {key: value}; GraphError for an item without ':='."""
    values = {}
    for item in items:
        key, sep, value = item.partition(':=')
        if not sep or not key:
            raise GraphError(f'{item!r}: arguments are key:=value (as for ros2 launch)')
        values[key] = value
    return values


def describe() -> str:
    """Every graph with its arguments and defaults."""
    lines = []
    for spec in GRAPHS.values():
        lines.append(f'{spec.name}: {spec.description}')
        lines += [f'    {a.name}:={a.default!r}  {a.description}' for a in spec.arguments]
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run a graph until Ctrl-C (0) or until a node exits (1); 2 on bad arguments."""
    ap = argparse.ArgumentParser(prog='graph', description=__doc__.splitlines()[0])
    ap.add_argument('name', nargs='?', help=f'one of {sorted(GRAPHS)}')
    ap.add_argument('assignments', nargs='*', metavar='key:=value')
    ap.add_argument('--list', action='store_true', help='the graphs and their arguments')
    ap.add_argument(
        '--print',
        action='store_true',
        dest='print_only',
        help="print each node's command; start nothing",
    )
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.list or not args.name:
        print(describe())
        return 0
    try:
        graph = build(args.name, parse_assignments(args.assignments))
    except GraphError as exc:
        print(f'graph: error: {exc}', file=sys.stderr)
        return 2
    if graph.includes:
        print(
            f'graph: error: {args.name} includes upstream launch files, which need `ros2 '
            f'launch gnfactor_bringup {args.name}.launch.py`. Or start them yourself:\n'
            + '\n'.join(f'  {i.command()}' for i in graph.includes)
            + '\nand run this again with launch_drivers:=false.',
            file=sys.stderr,
        )
        return 2
    if args.print_only:
        for node in graph.nodes:
            print(shlex.join(node.command()))
        return 0
    # Ctrl-C and SIGTERM set a flag: a KeyboardInterrupt raised at a random point (inside
    # Popen.poll, holding its lock) could leave the shutdown waiting on that lock forever.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with ProcessGraph(graph.nodes) as running:
        print(f'graph {args.name}: {len(graph.nodes)} nodes running; Ctrl-C stops them', flush=True)
        while not stop.wait(0.5):
            if running.failed():
                print(
                    f'graph {args.name}: node(s) exited: {running.failed()}; stopping the rest',
                    file=sys.stderr,
                )
                return 1
        print(f'graph {args.name}: stopping', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
