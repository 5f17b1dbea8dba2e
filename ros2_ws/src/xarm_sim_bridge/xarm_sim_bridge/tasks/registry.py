"""The task registry and episode start: (task, variation, seed) -> a reproducible scene (no ROS)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .base import COLOUR_NAMES, Task, TaskEpisode
from .close_jar import CloseJar
from .drag_stick import DragStick, DragStickDistractors
from .kitchen import KitchenFaucet, KitchenOven, KitchenTeapot
from .meat_off_grill import MeatOffGrill
from .open_drawer import OpenDrawer, OpenDrawerNewPosition
from .push_buttons import PushButtons, PushButtonsDistractors
from .put_in_drawer import PutInDrawer
from .slide_block import SlideBlock, SlideLarge, SlideSmall
from .stack_blocks import StackBlocks
from .sweep_to_dustpan import SweepToDustpan
from .turn_tap import TurnTap, TurnTapNewPosition

TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        OpenDrawer(),
        TurnTap(),
        SlideBlock(),
        PushButtons(),
        StackBlocks(),
        CloseJar(),
        MeatOffGrill(),
        PutInDrawer(),
        DragStick(),
        SweepToDustpan(),
        # The generalisation tasks (Table 6): evaluated, never collected.
        SlideLarge(),
        SlideSmall(),
        OpenDrawerNewPosition(),
        TurnTapNewPosition(),
        PushButtonsDistractors(),
        DragStickDistractors(),
        # The real robot's tasks in two simulated kitchens.
        KitchenOven(),
        KitchenFaucet(),
        KitchenTeapot(),
    )
}
# Physics steps run after building, so objects placed at rest heights settle identically.
SETTLE_STEPS = 40


class UnknownTask(KeyError):
    """A task name that is not in the registry; the message lists the known ones."""

    def __str__(self) -> str:
        return str(self.args[0])


def get_task(name: str) -> Task:
    """Return the registered task `name`, or raise UnknownTask naming the valid ones."""
    if name not in TASKS:
        raise UnknownTask(f'unknown task {name!r}; tasks are: {", ".join(TASKS)}')
    return TASKS[name]


def episode_rng(seed: int) -> np.random.Generator:
    """Return the generator an episode's layout is drawn from (only the seed matters)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f'seed must be a non-negative integer, got {seed!r}')
    return np.random.default_rng(int(seed))


def check_distractor_pool(task: Task, pool: Sequence[str]) -> tuple[str, ...]:
    """`pool` as a tuple of palette colours, or ValueError naming what is wrong.

    An empty pool is always valid (the task's own layouts); a non-empty one needs a task whose
    build takes it (Task.takes_distractor_pool) and colours of the palette.
    """
    if isinstance(pool, str) or not all(isinstance(c, str) for c in pool):
        raise ValueError(f'distractor_pool must be a list of colour names, got {pool!r}')
    pool = tuple(pool)
    if not pool:
        return pool
    if not task.takes_distractor_pool:
        takes = [t.name for t in TASKS.values() if t.takes_distractor_pool]
        raise ValueError(
            f'task {task.name!r} has no distractor pool (tasks with one: {", ".join(takes)})'
        )
    unknown = [c for c in pool if c not in COLOUR_NAMES]
    if unknown:
        raise ValueError(
            f'distractor_pool: {unknown} not in the palette ({", ".join(COLOUR_NAMES)})'
        )
    return pool


def start_episode(
    world,
    task: str,
    variation: int,
    seed: int,
    distractor_pool: Sequence[str] = (),
    counterpart: bool = False,
) -> TaskEpisode:
    """Clear the previous task's bodies, send the arm home, build (task, variation, seed).

    distractor_pool: palette colours the distractors are drawn from first (collect's
    --distractor-pool; empty: the task's own layouts). counterpart: the same scene, with the
    instruction naming its first pool distractor (collect's --counterpart; Task.check_counterpart).
    Raises UnknownTask / ValueError (bad variation, seed, pool or counterpart) before touching
    the world.
    """
    t = get_task(task)
    variation = t.check_variation(variation)
    rng = episode_rng(seed)
    pool = check_distractor_pool(t, distractor_pool)
    if counterpart:
        t.check_counterpart(variation, pool)
    world.clear_objects()
    world.reset()
    # Only a pool changes the call, so every task's own layouts stay exactly as they were.
    if counterpart:
        episode = t.build(world, variation, rng, pool, counterpart=True)
    elif pool:
        episode = t.build(world, variation, rng, pool)
    else:
        episode = t.build(world, variation, rng)
    episode.seed = int(seed)
    world.step(SETTLE_STEPS)
    return episode


@dataclass
class EpisodeRequest:
    """A validated request to start (task, variation, seed); episode_id is echoed back."""

    task: str
    variation: int
    seed: int
    episode_id: str
    distractor_pool: tuple[str, ...] = ()
    counterpart: bool = False


def parse_episode_request(text: str, default_id: str) -> EpisodeRequest:
    """Parse the JSON of an /sim/episode message; ValueError names the bad field and why.

    E.g. {"task": "push_buttons", "variation": 3, "seed": 7, "episode_id": "optional"}; an
    optional "distractor_pool": ["gray", "azure"] for the tasks that take one, and with it an
    optional "counterpart": true (Task.check_counterpart).
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f'not JSON ({exc.msg} at character {exc.pos})') from None
    if not isinstance(doc, dict):
        raise ValueError(f'expected a JSON object, got {type(doc).__name__}')
    missing = [k for k in ('task', 'variation', 'seed') if k not in doc]
    if missing:
        raise ValueError(f'missing field(s) {missing}')
    if not isinstance(doc['task'], str):
        raise ValueError(f'field "task" must be a string, got {doc["task"]!r}')
    task = get_task(doc['task'])
    variation = doc['variation']
    if isinstance(variation, bool) or not isinstance(variation, int):
        raise ValueError(f'field "variation" must be an integer, got {variation!r}')
    task.check_variation(variation)
    episode_rng(doc['seed'])  # validates the seed
    pool = check_distractor_pool(task, doc.get('distractor_pool', ()))
    counterpart = doc.get('counterpart', False)
    if not isinstance(counterpart, bool):
        raise ValueError(f'field "counterpart" must be true or false, got {counterpart!r}')
    if counterpart:
        task.check_counterpart(variation, pool)
    episode_id = doc.get('episode_id', default_id)
    return EpisodeRequest(
        task.name, variation, int(doc['seed']), str(episode_id), pool, counterpart
    )
