"""/gnfactor/episode/event payloads (std_msgs/String, a JSON object); no ROS.

A keyframe mark is `{"event": "keyframe", "index": i, ...}`: the teleop node sends one per
menu press, the scripted expert one per reached keyframe; the recorder stores them and the
dataset readers take the marked frames as keyframes (docs/interfaces.md).
"""

from __future__ import annotations

import json
from typing import Any, Sequence


def keyframe_event(
    index: int,
    *,
    source: str | None = None,
    note: str | None = None,
    stamp: Sequence[int] | None = None,
    episode_id: str | None = None,
    time: Sequence[int] | None = None,
) -> str:
    """Return the event payload marking keyframe `index` (0-based) of the episode.

    Optional fields go in only when given (not None): `source` ('teleop', 'expert'), `note`
    (a label; '' is written as ''), `stamp` (the keyframe's header stamp as [sec, nanosec]),
    `episode_id` (the sim episode), `time` (when the keyframe was reached or marked, the
    publisher's ROS clock as [sec, nanosec]: sim time under use_sim_time). Readers place the
    mark at `time`, not at the event's receive time: under load a recorder received all of an
    episode's marks together at its end.
    """
    event: dict[str, Any] = {'event': 'keyframe', 'index': int(index)}
    if source is not None:
        event['source'] = source
    if note is not None:
        event['note'] = note
    if stamp is not None:
        sec, nanosec = stamp
        event['stamp'] = [int(sec), int(nanosec)]
    if episode_id is not None:
        event['episode_id'] = episode_id
    if time is not None:
        sec, nanosec = time
        event['time'] = [int(sec), int(nanosec)]
    return json.dumps(event)


def event_time_ns(event: dict[str, Any]) -> int | None:
    """Return a keyframe event's `time` in ns, or None when it has none (or a malformed one)."""
    t = event.get('time')
    if (
        isinstance(t, list)
        and len(t) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in t)
    ):
        return t[0] * 1_000_000_000 + t[1]
    return None


def parse_keyframe_event(text: str) -> dict[str, Any] | None:
    """Return the event dict if `text` is a keyframe mark, else None.

    None when it is not JSON, not an object, nested too deeply, or another event: a malformed
    event is recorded, but marks no keyframe.
    """
    try:
        event = json.loads(text)
    except (ValueError, RecursionError):
        return None
    if isinstance(event, dict) and event.get('event') == 'keyframe':
        return event
    return None
