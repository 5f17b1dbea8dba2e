"""Model cards: what a checkpoint was trained on, how, and how well it did.

Every checkpoint directory that `train` writes holds `card.json` (machine-readable, format
`gnfactor-card/1`) and `README.md` (rendered from it). `evaluate --record-card` appends its
success table; `inspect --checkpoint` prints it; `act` logs its summary and checks each
instruction against the trained ones; `demo` refuses a task the card does not list.

No torch, no rclpy: act, inspect, evaluate and demo read cards without loading a model.

card.json:

    {"format": "gnfactor-card/1",
     "model_sha256": sha256 of the model.safetensors it describes,
     "config": {"name", "sha256"},          # sha256 of the config's canonical JSON
     "training": {"steps", "wall_seconds", "machine": {...}, "language_encoder",
                  "feature_loss", "command", "date",
                  "init_from": {"checkpoint", "model_sha256", "config", "steps", "tasks"},
                  "instruction_check": {"max_logit_change", "target_shift", "instructions"}},
                  # init_from only for a run that started from other weights (train --init);
                  # its tasks are those of the initial weights' card; instruction_check: how
                  # far the task's instructions move the translation head (train.py)
     "data": {"episodes", "tasks": [TaskData], "sources": [DataSource]},
     "evaluations": [Evaluation],
     "unknown": [str],                      # what this card cannot say, and why
     "notes": [str]}
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import platform
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence, Union

CARD_FORMAT = 'gnfactor-card/1'
CARD_NAME = 'card.json'
README_NAME = 'README.md'
PathLike = Union[str, os.PathLike]
# Below this share of the translation head's probability that a task's instructions move, the
# policy is taken to ignore its instruction (train.instruction_check, docs/model.md).
INSTRUCTION_IGNORED_BELOW = 0.01


class CardError(ValueError):
    """A card.json that cannot be read or does not fit its checkpoint; the message says why."""


@dataclass
class TaskData:
    """The demonstrations of one task: variations, exact instructions, count and seeds."""

    task: str
    variations: list[int] = field(default_factory=list)
    instructions: list[str] = field(default_factory=list)
    demonstrations: int = 0
    seeds: list[int] = field(default_factory=list)  # layout seeds, where the episodes have them
    sources: list[str] = field(default_factory=list)  # DataSource.label() of their sources


@dataclass
class DataSource:
    """One `train --data` source: a collect run, recorded bags (teleop) or a sample cache."""

    kind: str  # 'collect', 'bags' or 'sample_cache'
    path: str
    episodes: int = 0
    details: dict[str, Any] = field(default_factory=dict)  # collect: task, variations, seed, ...

    def label(self) -> str:
        """Return a short description, e.g. "collect data/push (seed 0)"."""
        seed = self.details.get('seed')
        return f'{self.kind} {self.path}' + (f' (seed {seed})' if seed is not None else '')


@dataclass
class Evaluation:
    """One `evaluate` run of this checkpoint: its layouts and its success table (%).

    seed_ranges: the layout seeds of each evaluation seed group, [first, last] inclusive.
    episodes_per_variation_and_seed, or (evaluate --episodes-per-task, None in the other)
    episodes_per_task_and_seed: how many episodes each seed group ran.
    summary: evaluate's per task {'all': stats, 'variations': {v: stats}} (mean, std, per_seed,
    episodes).
    """

    date: str
    tasks: list[str]
    seeds: int
    episodes_per_variation_and_seed: Optional[int]
    seed_ranges: list[list[int]]
    summary: dict[str, Any]
    split: str = 'test'  # 'test' (no choice saw these layouts) or 'validation'
    # Keyframes per episode: one number, or each task's ({task: n}) when they differ.
    keyframe_budget: Optional[Union[int, dict[str, int]]] = None
    results: str = ''  # the results.json it came from
    complete: bool = True
    episodes_per_task_and_seed: Optional[int] = None


@dataclass
class ModelCard:
    """The card of one checkpoint (see the module docstring)."""

    model_sha256: str = ''
    config: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)
    evaluations: list[Evaluation] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    # -- views --------------------------------------------------------------------------------
    @property
    def tasks(self) -> list[TaskData]:
        """The trained tasks, in the card's order."""
        return [TaskData(**t) for t in self.data.get('tasks', [])]

    @property
    def initial_tasks(self) -> list[TaskData]:
        """The tasks the initial weights were trained on (train --init; else empty)."""
        return [TaskData(**t) for t in (self.training.get('init_from') or {}).get('tasks', [])]

    def trained_tasks(self) -> list[TaskData]:
        """Every task the weights learned: this run's, then the initial weights' (merged).

        A task in both gets the union of variations, instructions and seeds, and the sum of
        demonstrations.
        """
        merged: dict[str, TaskData] = {}
        for t in self.tasks + self.initial_tasks:
            m = merged.setdefault(t.task, TaskData(t.task))
            m.variations = sorted(set(m.variations) | set(t.variations))
            m.instructions = sorted(set(m.instructions) | set(t.instructions))
            m.seeds = sorted(set(m.seeds) | set(t.seeds))
            m.demonstrations += t.demonstrations
            m.sources += [s for s in t.sources if s not in m.sources]
        return list(merged.values())

    def task_names(self) -> list[str]:
        """Return the names of the trained tasks ('unknown' where the data did not say)."""
        return [t.task for t in self.trained_tasks()]

    def instructions(self) -> list[str]:
        """Return every trained instruction, exactly as in the demonstrations (both runs)."""
        return sorted({i for t in self.trained_tasks() for i in t.instructions})

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON object (format tag first)."""
        doc = asdict(self)
        return {'format': CARD_FORMAT, **doc}

    @classmethod
    def from_dict(cls, doc: Any, where: str = 'card') -> 'ModelCard':
        """Read a card from its JSON object; CardError naming `where` when it is not one."""
        if not isinstance(doc, Mapping):
            raise CardError(f'{where}: a JSON object expected, got {type(doc).__name__}')
        doc = dict(doc)
        form = doc.pop('format', None)
        if form != CARD_FORMAT:
            raise CardError(f'{where}: format {form!r}, expected {CARD_FORMAT!r}')
        names = set(cls.__dataclass_fields__)
        unknown_keys = sorted(set(doc) - names)
        if unknown_keys:
            raise CardError(f'{where}: unknown keys {unknown_keys}')
        try:
            evaluations = [Evaluation(**e) for e in doc.pop('evaluations', [])]
            card = cls(**doc, evaluations=evaluations)
            card.tasks  # every task entry must be a TaskData
        except TypeError as exc:
            raise CardError(f'{where}: {exc}') from None
        return card


# ------------------------------------------------------------------------------ building
# Settings added after the first cards were written, at the value that gives the model they had:
# left out of the hash at that value, so every existing card's config hash stays valid.
HASH_NEUTRAL_DEFAULTS = {
    ('model', 'lang_latents'): False,
    ('model', 'lang_film'): False,
    ('model', 'lang_match'): False,
    ('model', 'lang_gate'): False,
    ('train', 'train_only'): [],
    ('train', 'task_weights'): {},
}


def config_sha256(config_dict: Mapping[str, Any]) -> str:
    """Return the sha256 of a config's canonical JSON (sorted keys): same settings, same hash.

    A setting of HASH_NEUTRAL_DEFAULTS at its default is left out, as if it did not exist.
    """
    config_dict = {k: dict(v) if isinstance(v, Mapping) else v for k, v in config_dict.items()}
    for (section, key), default in HASH_NEUTRAL_DEFAULTS.items():
        part = config_dict.get(section)
        if isinstance(part, dict) and key in part and part[key] == default:
            del part[key]
    text = json.dumps(config_dict, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()


def machine_description(device: str = 'cpu', torch_version: str = '', gpu: str = '') -> dict:
    """Return the machine a run used: CPU model and cores, OS, Python, torch, device."""
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    out = {
        'cpu': cpu,
        'cores': os.cpu_count(),
        'system': f'{platform.system()} {platform.release()} {platform.machine()}',
        'python': platform.python_version(),
        'device': device,
    }
    if torch_version:
        out['torch'] = torch_version
    if gpu:
        out['gpu'] = gpu
    return out


def tasks_from_episodes(
    episodes: Sequence[Mapping[str, Any]], source_labels: Optional[Mapping[str, str]] = None
) -> list[TaskData]:
    """Group episode metadata by task: variations, instructions, count, seeds, sources.

    episodes: one mapping per demonstration with 'instruction' and, where known, 'task',
    'variation', 'seed' and 'bag' (its path). source_labels: bag path -> DataSource.label().
    A missing task becomes 'unknown'. Tasks come in the order they first appear.
    """
    groups: dict[str, TaskData] = {}
    for ep in episodes:
        name = str(ep.get('task') or 'unknown')
        t = groups.setdefault(name, TaskData(task=name))
        t.demonstrations += 1
        if ep.get('variation') is not None and int(ep['variation']) not in t.variations:
            t.variations.append(int(ep['variation']))
        if ep.get('instruction') and ep['instruction'] not in t.instructions:
            t.instructions.append(str(ep['instruction']))
        if ep.get('seed') is not None:
            t.seeds.append(int(ep['seed']))
        label = (source_labels or {}).get(str(ep.get('bag', '')))
        if label and label not in t.sources:
            t.sources.append(label)
    for t in groups.values():
        t.variations.sort()
        t.instructions.sort()
        t.seeds.sort()
    return list(groups.values())


def unknowns_of(episodes: Sequence[Mapping[str, Any]]) -> list[str]:
    """Return what the episode metadata leaves unknown, one sentence each."""
    out = []
    n = len(episodes)
    for key, what in (('task', 'task'), ('variation', 'variation'), ('seed', 'layout seed')):
        missing = sum(1 for e in episodes if e.get(key) is None or e.get(key) == '')
        if missing:
            out.append(
                f'the {what} of {missing} of {n} demonstrations (their bags or sample-cache '
                f'shards do not record it)'
            )
    return out


def evaluation_from_results(
    results: Mapping[str, Any], results_path: str = '', split: str = 'test', date: str = ''
) -> Evaluation:
    """Build an Evaluation from evaluate's results.json document.

    The layout seeds of seed group s are first_seed + stride * s + [0, episodes - 1].
    """
    from datetime import datetime, timezone

    stride = int(results.get('seed_stride', 1000))
    first = int(results['first_seed'])
    per_task = results.get('episodes_per_task_and_seed')
    n = int(per_task if per_task is not None else results['episodes_per_variation_and_seed'])
    seeds = int(results['seeds'])
    return Evaluation(
        date=date or datetime.now(timezone.utc).strftime('%Y-%m-%dT%H:%M:%SZ'),
        tasks=list(results['summary']),
        seeds=seeds,
        episodes_per_variation_and_seed=None if per_task is not None else n,
        episodes_per_task_and_seed=None if per_task is None else n,
        seed_ranges=[[first + stride * s, first + stride * s + n - 1] for s in range(seeds)],
        summary=dict(results['summary']),
        split=split,
        keyframe_budget=results.get('keyframe_budget'),
        results=results_path,
        complete=bool(results.get('complete', True)),
    )


# ------------------------------------------------------------------------------ files
def read_card(directory: PathLike, model_sha256: Optional[str] = None) -> Optional[ModelCard]:
    """Return the card of a checkpoint directory, or None when it has no card.json.

    CardError when card.json is unreadable, not a card, or (given `model_sha256`, e.g. from
    manifest.json) describes other weights.
    """
    path = Path(directory) / CARD_NAME
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CardError(f'{path}: not readable JSON ({exc})') from None
    card = ModelCard.from_dict(doc, str(path))
    if model_sha256 and card.model_sha256 and card.model_sha256 != model_sha256:
        raise CardError(
            f'{path}: describes weights {card.model_sha256[:12]}..., but model.safetensors is '
            f'{model_sha256[:12]}...: the card belongs to another checkpoint'
        )
    return card


def read_checkpoint_card(directory: PathLike) -> tuple[Optional[ModelCard], dict]:
    """Return (card or None, manifest) of a checkpoint, the card checked against its weights.

    Reads manifest.json only (no weights); OSError / ValueError (CardError) say what is wrong.
    """
    d = Path(directory).expanduser()
    manifest = json.loads((d / 'manifest.json').read_text())
    return read_card(d, manifest.get('model_sha256')), manifest


def write_card(directory: PathLike, card: ModelCard) -> Path:
    """Write card.json and README.md into a checkpoint directory (each atomically)."""
    d = Path(directory)
    for name, text in (
        (CARD_NAME, json.dumps(card.to_dict(), indent=1) + '\n'),
        (README_NAME, render_markdown(card)),
    ):
        tmp = d / f'.{name}.tmp'
        tmp.write_text(text)
        os.replace(tmp, d / name)
    return d / CARD_NAME


def add_evaluation(directory: PathLike, evaluation: Evaluation) -> ModelCard:
    """Append an evaluation to a checkpoint's card and rewrite it; CardError without a card."""
    card = read_card(directory)
    if card is None:
        raise CardError(
            f'{Path(directory) / CARD_NAME}: no card to record into (train writes one; older '
            f'checkpoints: see docs/model.md, "Model cards")'
        )
    card.evaluations.append(evaluation)
    write_card(directory, card)
    return card


# ------------------------------------------------------------------------------ reading
def _rate(stats: Mapping[str, Any]) -> str:
    return f'{float(stats["mean"]):.1f} +- {float(stats["std"]):.1f} %'


def summary(card: ModelCard) -> str:
    """Return one line: config, steps, tasks with variations and demonstrations, last result."""
    cfg = card.config.get('name', '?')
    steps = card.training.get('steps')
    tasks = ', '.join(
        f'{t.task} ({len(t.variations)} variation{"s" * (len(t.variations) != 1)}, '
        f'{t.demonstrations} demos)'
        for t in card.tasks
    )
    line = f'{cfg}, {steps if steps is not None else "?"} steps'
    init = card.training.get('init_from')
    if init:
        line += f' (initialised from {init.get("config", "?")} at {init.get("steps", "?")} steps)'
    line += f'; trained on {tasks or "unknown"}'
    line += f'; {len(card.instructions())} instruction(s)'
    if card.evaluations:
        ev = card.evaluations[-1]
        rates = ', '.join(f'{t} {_rate(s["all"])}' for t, s in ev.summary.items())
        line += f'; {ev.split} success {rates} ({ev.seeds} seeds, layouts ' + (
            ', '.join(f'{a}-{b}' for a, b in ev.seed_ranges) + ')'
        )
    else:
        line += '; not evaluated'
    return line


def _budget_text(budget: Optional[Union[int, dict[str, int]]]) -> str:
    """Return an evaluation's keyframe budget for the card's text ('' when unknown)."""
    if not budget:
        return ''
    if isinstance(budget, dict):
        return '; keyframe budgets ' + ', '.join(f'{t} {n}' for t, n in budget.items())
    return f'; keyframe budget {budget}'


def render_markdown(card: ModelCard) -> str:
    """Return the card as a README.md a person reads."""
    tr, cfg = card.training, card.config
    lines = [
        f'# GNFactor checkpoint: {cfg.get("name", "?")}, {tr.get("steps", "?")} steps',
        '',
        summary(card) + '.',
        '',
        '## Training',
        '',
        f'- config: `{cfg.get("name", "?")}` (sha256 of its settings `{cfg.get("sha256", "?")}`)',
        f'- weights: model.safetensors sha256 `{card.model_sha256 or "?"}`',
        f'- steps: {tr.get("steps", "?")}; wall time: '
        + (f'{float(tr["wall_seconds"]) / 60:.1f} min' if tr.get('wall_seconds') else 'unknown'),
        f'- language encoder: {tr.get("language_encoder", "?")}',
        f'- feature distillation loss: {tr.get("feature_loss", "unknown")}',
    ]
    m = tr.get('machine') or {}
    if m:
        lines.append(
            '- machine: ' + ', '.join(f'{k} {v}' for k, v in m.items() if v not in (None, ''))
        )
    if tr.get('command'):
        lines.append(f'- command: `{tr["command"]}`')
    if tr.get('date'):
        lines.append(f'- date: {tr["date"]}')
    check = tr.get('instruction_check')
    if check:
        shift = check.get('target_shift')
        ignored = shift is not None and float(shift) < INSTRUCTION_IGNORED_BELOW
        lines.append(
            f'- instruction check: {len(check.get("instructions", []))} instructions of one task '
            f'move at most {float(shift or 0.0):.3g} of the translation probability (logits by '
            f'{float(check.get("max_logit_change", 0.0)):.3g}) on one training observation'
            + (' (**the policy ignores its instruction**)' if ignored else '')
        )
    init = tr.get('init_from')
    if init:
        lines.append(
            f'- initialised from: `{init.get("checkpoint", "?")}` ({init.get("config", "?")}, '
            f'{init.get("steps", "?")} steps; model.safetensors sha256 '
            f'`{init.get("model_sha256", "?")}`), trained on: '
            + (
                ', '.join(
                    f'{t.task} ({len(t.variations)} variations, {t.demonstrations} demos)'
                    for t in card.initial_tasks
                )
                or 'unknown (no card)'
            )
        )
    lines += [
        '',
        '## Training data',
        '',
        f'{card.data.get("episodes", "?")} demonstrations.',
        '',
        '| task | variations | demonstrations | layout seeds | sources |',
        '|---|---|---|---|---|',
    ]
    for t in card.tasks:
        seeds = f'{min(t.seeds)}-{max(t.seeds)} ({len(t.seeds)})' if t.seeds else 'unknown'
        lines.append(
            f'| {t.task} | {", ".join(map(str, t.variations)) or "unknown"} | '
            f'{t.demonstrations} | {seeds} | {"; ".join(t.sources) or "unknown"} |'
        )
    lines += ['', 'Trained instructions:', '']
    lines += [f'- "{i}"' for i in card.instructions()] or ['- unknown']
    for ev in card.evaluations:
        lines += [
            '',
            f'## Evaluation ({ev.split} layouts, {ev.date})',
            '',
            f'{ev.seeds} seed(s) x '
            + (
                f'{ev.episodes_per_task_and_seed} episode(s) per task (variations in turn); '
                if ev.episodes_per_task_and_seed is not None
                else f'{ev.episodes_per_variation_and_seed} episode(s) per variation; '
            )
            + 'layout seeds '
            + ', '.join(f'{a}-{b}' for a, b in ev.seed_ranges)
            + _budget_text(ev.keyframe_budget)
            + ('' if ev.complete else '; **INCOMPLETE**'),
            '',
            '| task | variation | success % | per seed | episodes |',
            '|---|---|---|---|---|',
        ]
        for task, t in ev.summary.items():
            for v, s in t.get('variations', {}).items():
                per = ', '.join(f'{float(x):.0f}' for x in s.get('per_seed', []))
                lines.append(f'| {task} | {v} | {_rate(s)} | {per} | {s.get("episodes", "")} |')
            a = t['all']
            per = ', '.join(f'{float(x):.0f}' for x in a.get('per_seed', []))
            lines.append(f'| **{task}** | all | **{_rate(a)}** | {per} | {a.get("episodes", "")} |')
        if ev.results:
            lines += ['', f'From `{ev.results}`.']
    if card.unknown:
        lines += ['', '## Not known', '']
        lines += [f'- {u}' for u in card.unknown]
    if card.notes:
        lines += ['', '## Notes', '']
        lines += [f'- {n}' for n in card.notes]
    return '\n'.join(lines) + '\n'


# ------------------------------------------------------------------------------ instructions
def normalize_instruction(text: str) -> str:
    """Return the comparable form of an instruction: lower case, single spaces, no final '.'."""
    return ' '.join(text.lower().split()).rstrip('.!').strip()


class TrainedInstructions:
    """The instructions a checkpoint was trained on, to check a new one against."""

    def __init__(self, instructions: Iterable[str]) -> None:
        self.instructions = sorted(set(instructions))
        self._normal = {normalize_instruction(i): i for i in self.instructions}

    def __len__(self) -> int:
        return len(self.instructions)

    def known(self, instruction: str) -> bool:
        """Return True if the instruction is a trained one (up to case, spaces, final '.')."""
        return normalize_instruction(instruction) in self._normal

    def nearest(self, instruction: str, n: int = 3) -> list[str]:
        """Return the n trained instructions most like this one (difflib ratio), best first."""
        close = difflib.get_close_matches(
            normalize_instruction(instruction), list(self._normal), n=n, cutoff=0.0
        )
        return [self._normal[c] for c in close]
