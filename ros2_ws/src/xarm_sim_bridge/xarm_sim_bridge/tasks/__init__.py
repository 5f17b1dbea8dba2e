"""The simulated task suite: GNFactor's ten RLBench tasks and its generalisation tasks (no ROS).

`TASKS[name]` is a Task; `start_episode(world, name, variation, seed)` builds a reproducible
episode and returns its TaskEpisode (success check, expert keyframes). See docs/tasks.md.
"""

from .base import COLOUR_NAMES, COLOURS, ExpertKeyframe, Task, TaskEpisode
from .registry import (
    TASKS,
    EpisodeRequest,
    UnknownTask,
    check_distractor_pool,
    get_task,
    parse_episode_request,
    start_episode,
)

__all__ = [
    'COLOURS',
    'COLOUR_NAMES',
    'EpisodeRequest',
    'ExpertKeyframe',
    'Task',
    'TaskEpisode',
    'TASKS',
    'UnknownTask',
    'check_distractor_pool',
    'get_task',
    'parse_episode_request',
    'start_episode',
]
