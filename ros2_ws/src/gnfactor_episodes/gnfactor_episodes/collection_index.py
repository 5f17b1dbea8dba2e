"""The collection index: `index.json` of a `collect` output directory; no ROS, no rosbags.

Written by `ros2 run gnfactor_bringup collect` (atomically, after every episode, with
`"complete": false` until the run has finished); read by the training data loader
(gnfactor_policy.episode_dataset). Format `gnfactor-episodes/1`, a JSON object:

    {"format": "gnfactor-episodes/1", "task": ..., "variations": [...], "requested": N,
     "seed": S, "nerf_views": V, "camera_rate": Hz, "max_replacements": R,
     "approach_noise": m, "nerf_every": N, "replaced": n, "episodes": [entry, ...],
     "failed": [entry, ...],
     "complete": bool, "errors": [str, ...]}

An entry (`IndexEntry`) is one episode: index, task, variation, seed, instruction, keyframes
(reached), statuses, approach_shifts, sim_seconds, wall_seconds, success; a kept episode
(in "episodes") adds path (its bag directory, relative to the index), nerf_views and messages
(written per topic); a discarded one (in "failed") adds reason. Keys this module does not know
are kept as they are (`extra`). Readers accept an index without "format" or without the run's
settings (a hand-made list of bags: `{"episodes": [{"path": ..., "success": true}]}`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

INDEX_NAME = 'index.json'
INDEX_FORMAT = 'gnfactor-episodes/1'


class CollectionIndexError(ValueError):
    """A file is not a readable collection index; the message names it and says why."""


def _to_dict(obj, optional: tuple[str, ...]) -> dict[str, Any]:
    out = {f.name: getattr(obj, f.name) for f in fields(obj) if f.name != 'extra'}
    for name in optional:
        if out[name] is None:
            del out[name]
    return {**out, **obj.extra}


def _split(cls, doc: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(known fields, other keys) of a JSON object read for dataclass `cls`."""
    names = {f.name for f in fields(cls)} - {'extra'}
    return (
        {k: v for k, v in doc.items() if k in names},
        {k: v for k, v in doc.items() if k not in names},
    )


@dataclass
class IndexEntry:
    """One episode of a collect run: kept (success, a bag at `path`) or discarded (`reason`)."""

    index: int = 0
    task: str = ''
    variation: int = 0
    seed: int = 0
    instruction: str = ''
    keyframes: int = 0  # reached (statuses until the first that is not SUCCEEDED)
    statuses: list[str] = field(default_factory=list)
    approach_shifts: list = field(default_factory=list)  # m, per approach keyframe
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    success: bool = True
    path: str | None = None  # kept: bag directory, relative to the index's directory
    nerf_views: int | None = None  # kept: ring views per keyframe
    messages: dict[str, int] | None = None  # kept: messages written per topic
    reason: str | None = None  # discarded: why
    extra: dict[str, Any] = field(default_factory=dict)  # keys this version does not know

    _OPTIONAL = ('path', 'nerf_views', 'messages', 'reason')

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON object (the optional fields only when set)."""
        return _to_dict(self, self._OPTIONAL)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> 'IndexEntry':
        """Read an entry from its JSON object; CollectionIndexError when it is not one."""
        if not isinstance(doc, Mapping):
            raise CollectionIndexError(f'an entry must be a JSON object, got {type(doc).__name__}')
        known, extra = _split(cls, doc)
        entry = cls(**known, extra=extra)
        if entry.success and not isinstance(entry.path, str):
            raise CollectionIndexError(f'kept episode {entry.index} has no path')
        return entry


@dataclass
class CollectionIndex:
    """index.json: the run's settings, kept episodes and discarded failures."""

    task: str = ''
    variations: list[int] = field(default_factory=list)
    requested: int = 0
    seed: int = 0
    nerf_views: int = 0
    camera_rate: float = 0.0
    max_replacements: int = 0
    approach_noise: float = 0.0  # m, gnfactor_bringup.expert_noise.perturb_approach
    nerf_every: int | None = None  # ring views with every N-th camera frame; None: not recorded
    # Palette colours each layout drew a distractor from first (collect --distractor-pool).
    distractor_pool: list[str] = field(default_factory=list)
    # Each layout's counterpart: the instruction names its first pool distractor (--counterpart).
    counterpart: bool = False
    replaced: int = 0  # failed expert episodes replaced so far
    episodes: list[IndexEntry] = field(default_factory=list)
    failed: list[IndexEntry] = field(default_factory=list)
    complete: bool = False
    errors: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)  # keys this version does not know

    def add(self, entry: IndexEntry) -> None:
        """Add a finished episode to `episodes` (success) or `failed`, both kept by index."""
        entries = self.episodes if entry.success else self.failed
        entries.append(entry)
        entries.sort(key=lambda e: e.index)

    def bag_paths(self, root: str | os.PathLike) -> list[Path]:
        """Return the bag directories of the kept episodes, `root` being the index's directory."""
        return [Path(root) / e.path for e in self.episodes if e.success]

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON object (format tag first)."""
        doc = _to_dict(self, ('nerf_every',))  # absent in indexes written before it existed
        if not doc['distractor_pool']:  # written only when used: older indexes stay as they are
            del doc['distractor_pool']
        if not doc['counterpart']:
            del doc['counterpart']
        doc['episodes'] = [e.to_dict() for e in self.episodes]
        doc['failed'] = [e.to_dict() for e in self.failed]
        return {'format': INDEX_FORMAT, **doc}

    @classmethod
    def from_dict(cls, doc: Any) -> 'CollectionIndex':
        """Read an index from its JSON object; CollectionIndexError when it is not one."""
        if not isinstance(doc, Mapping):
            raise CollectionIndexError(f'a JSON object expected, got {type(doc).__name__}')
        doc = dict(doc)
        form = doc.pop('format', INDEX_FORMAT)
        if form != INDEX_FORMAT:
            raise CollectionIndexError(f'format {form!r}, not {INDEX_FORMAT!r}')
        if not isinstance(doc.get('episodes'), list):
            raise CollectionIndexError('no "episodes" list')
        if not isinstance(doc.get('failed', []), list):
            raise CollectionIndexError('"failed" is not a list')
        known, extra = _split(cls, doc)
        known['episodes'] = [IndexEntry.from_dict(e) for e in known['episodes']]
        known['failed'] = [
            IndexEntry.from_dict({'success': False, **e})
            if isinstance(e, Mapping)
            else IndexEntry.from_dict(e)
            for e in known.get('failed', [])
        ]
        try:
            return cls(**known, extra=extra)
        except TypeError as exc:
            raise CollectionIndexError(str(exc)) from None


def index_file(path: str | os.PathLike) -> Path:
    """Return the index file of `path`: `path/index.json` for a directory, else `path` itself."""
    p = Path(path)
    return p / INDEX_NAME if p.is_dir() else p


def write_json_atomic(path: str | os.PathLike, value: Any) -> None:
    """Write JSON under a temporary name and rename: readers see the old or the new file."""
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.tmp')
    tmp.write_text(json.dumps(value, indent=1))
    os.replace(tmp, path)


def write_collection_index(path: str | os.PathLike, index: CollectionIndex) -> Path:
    """Write `index` to `path` (a file, or a directory: its index.json) atomically; the file."""
    p = index_file(path)
    write_json_atomic(p, index.to_dict())
    return p


def read_collection_index(path: str | os.PathLike) -> CollectionIndex:
    """Read the index in `path` (the file or its directory).

    CollectionIndexError naming the file when it cannot be read or is not a collection index.
    """
    p = index_file(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise CollectionIndexError(f'{p}: not a readable collection index ({exc})') from None
    try:
        return CollectionIndex.from_dict(doc)
    except CollectionIndexError as exc:
        raise CollectionIndexError(f'{p}: not a collection index ({exc})') from None
