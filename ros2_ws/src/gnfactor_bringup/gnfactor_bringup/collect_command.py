"""`ros2 run gnfactor_bringup collect --task T --episodes N --out DIR`: expert demonstrations.

Starts, per worker process, one long-lived graph on its own ROS_DOMAIN_ID: `sim` (faster than
real time, publishing /clock; 128x128 camera; optional NeRF ring views), `trajectory` and
`record` (both on sim time). Each episode: the sim builds (task, variation, seed), the recorder
gets the episode metadata and starts a bag, the scripted expert runs its keyframes (a mark per
reached keyframe; the sim renders the ring views there, and with every --nerf-every-th camera
frame: the observation-time field targets), the success flag goes into the
metadata and the bag is closed. Failed expert episodes are discarded (they are no
demonstrations) and counted; each is replaced by an episode of the same variation on a new
layout, up to --max-replacements, so that --episodes demonstrations are kept. DIR gets one bag
per successful episode and `index.json`, rewritten atomically after every episode with
`"complete": false` until the run has finished. Seeds are `--seed + episode index` (the
replacements continue the numbering after the planned episodes); variations cycle through
`--variations`; they must stay in the train range [0, 100000) (gnfactor_bringup.layout_splits:
the validation and test layouts are never demonstrated). `--approach-noise M` shifts the
expert's free-space approach keyframes by a seeded random offset of up to M metres per axis
(gnfactor_bringup.expert_noise), so that the demonstrations show recovering from a slightly
wrong start; the shifts go into the bag's metadata and index.json.

`--resume` continues an interrupted collection in DIR (a killed process, a session's end): its
index.json must have been written by a collect with the same settings. Kept and discarded
episodes stay as they are; planned episodes without an entry run on their own layouts; a
variation still short of its planned demonstrations (a failure whose replacement never finished)
gets new replacements on unused layouts, within --max-replacements. Unfinished bags of the
interrupted run are moved to DIR/.interrupted (removed once the collection is complete); a bag
moved into place whose index entry was never written is removed, and its episode runs again on
the same layout.

A bad task, variation or output path prints an error and exits 2 before anything is written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from gnfactor_episodes.collection_index import (
    INDEX_NAME,
    CollectionIndex,
    CollectionIndexError,
    IndexEntry,
    read_collection_index,
    write_collection_index,
)
from gnfactor_episodes.topics import (
    COLOR_TOPIC,
    DEFAULT_TOPIC_TYPES,
    NERF_COLOR_TOPIC,
    NERF_VIEW_TOPIC_TYPES,
    OBSERVATION_SET_PREFIX,
    topic_type_entries,
)

from .expert_agent import ExpertAgent
from .layout_splits import check_split
from .process_graph import NodeProcess, share_path
from .sim_workers import (
    EpisodeJob,
    SimSession,
    SimWorkerConfig,
    UsageError,
    WaitTimeout,
    add_sim_speed_argument,
    check_output_dir,
    default_domain,
    domain_ids,
    resolve_variations,
    run_pool,
    serve_worker,
    sim_nodes,
)

RECORDER_QUEUE_DEPTH = 500  # the recorder's keep-last depth per topic in collect's graphs


@dataclass
class CollectConfig(SimWorkerConfig):
    """A collect worker's settings.

    settle_time (sim s before and after the expert's keyframes), keyframe_timeout (wall s per
    keyframe), nerf_timeout (wall s for an episode's ring views to arrive), approach_noise
    (m, expert_noise), min_free_bytes (the recorder stops an episode below it).
    """

    settle_time: float = 0.5
    keyframe_timeout: float = 60.0
    nerf_timeout: float = 30.0
    approach_noise: float = 0.0
    min_free_bytes: int = 512 << 20
    distractor_pool: tuple[str, ...] = ()
    counterpart: bool = False


# ------------------------------------------------------------------------------ validation


def episode_plan(
    task: str, variations: Sequence[int], episodes: int, seed: int = 0
) -> list[EpisodeJob]:
    """Episode i: variation variations[i % len], layout seed `seed + i` (deterministic)."""
    return [
        EpisodeJob(i, task, int(variations[i % len(variations)]), int(seed) + i)
        for i in range(episodes)
    ]


@dataclass
class DemonstrationQuota:
    """Replaces failed expert episodes until `requested` demonstrations are kept.

    A failed episode gets a replacement of the same task and variation with the next unused
    episode index (layout seed `seed + index`), at most `max_replacements` in all.
    """

    requested: int
    seed: int
    max_replacements: int
    kept: int = 0
    replaced: int = 0

    def on_result(self, job: EpisodeJob, success: bool) -> list[EpisodeJob]:
        """Return the jobs to add after `job` finished.

        One replacement when it failed and the budget allows, else none.
        """
        if success:
            self.kept += 1
            return []
        if self.replaced >= self.max_replacements:
            return []
        self.replaced += 1
        index = self.requested + self.replaced - 1
        return [EpisodeJob(index, job.task, job.variation, self.seed + index, job.group)]


def resume_jobs(index: CollectionIndex) -> tuple[list[EpisodeJob], int]:
    """Return the jobs an interrupted collection still has to run, and its replacements count.

    Planned episodes (index < requested) without an entry run again on their own layouts. A
    variation whose kept plus still-planned episodes fall short of its planned count (a failure
    whose replacement was queued but never finished) gets new replacements on indices after every
    one used so far (an unfinished replacement's index counts as used), while
    `index.max_replacements` allows.
    """
    plan = episode_plan(index.task, index.variations, index.requested, index.seed)
    done = {e.index for e in index.episodes + index.failed}
    jobs = [j for j in plan if j.index not in done]
    planned = Counter(j.variation for j in plan)
    covered = Counter(e.variation for e in index.episodes) + Counter(j.variation for j in jobs)
    next_index = max([index.requested + index.replaced - 1, *done]) + 1
    replaced = next_index - index.requested
    for variation in sorted(planned):
        for _ in range(planned[variation] - covered[variation]):
            if replaced >= index.max_replacements:
                break
            jobs.append(EpisodeJob(next_index, index.task, variation, index.seed + next_index))
            next_index += 1
            replaced += 1
    return jobs, replaced


def check_resumable(out: Path, expected: CollectionIndex) -> CollectionIndex:
    """Return the index of the collection in `out` to resume; UsageError when it is not one.

    Its settings must equal `expected`'s (this run's arguments), and every kept episode's bag must
    be there.
    """
    path = out / INDEX_NAME
    if not path.is_file():
        raise UsageError(f'--resume: {path} does not exist (nothing to resume; drop --resume)')
    try:
        index = read_collection_index(path)
    except CollectionIndexError as exc:
        raise UsageError(f'--resume: {exc}') from None
    settings = (
        ('task', '--task'),
        ('variations', '--variations'),
        ('requested', '--episodes'),
        ('seed', '--seed'),
        ('nerf_views', '--nerf-views'),
        ('nerf_every', '--nerf-every'),
        ('camera_rate', '--camera-rate'),
        ('max_replacements', '--max-replacements'),
        ('approach_noise', '--approach-noise'),
        ('distractor_pool', '--distractor-pool'),
        ('counterpart', '--counterpart'),
    )
    for name, flag in settings:
        before, now = getattr(index, name), getattr(expected, name)
        if before is not None and before != now:
            raise UsageError(
                f'--resume: {path} was collected with {flag} {before}, this run asks for {now} '
                '(resume with the same arguments, or collect into a new directory)'
            )
    missing = [p for p in index.bag_paths(out) if not p.is_dir()]
    if missing:
        raise UsageError(
            f'--resume: {len(missing)} kept bag(s) of {path} are missing, e.g. {missing[0]}'
        )
    return index


# ------------------------------------------------------------------------------ worker pool


# ------------------------------------------------------------------------------ collect worker
def _topic_types(nerf: bool) -> list[str]:
    return topic_type_entries({**DEFAULT_TOPIC_TYPES, **(NERF_VIEW_TOPIC_TYPES if nerf else {})})


def _collect_worker(k: int, domain_id: int, config: CollectConfig, jobs_q, out_q) -> None:
    """Worker process: one graph, then the episodes it is handed (results on out_q)."""
    out = Path(config.out)
    incoming = out / '.incoming' / f'worker_{k}'

    def start() -> SimSession:
        incoming.mkdir(parents=True, exist_ok=True)
        calibration = incoming / 'camera_calibration.yaml'
        nerf = int(config.nerf_views) > 0
        nodes = [
            *sim_nodes(config, calibration),
            NodeProcess(
                'gnfactor_episodes',
                'record',
                [share_path('gnfactor_episodes', 'config', 'record.yaml')],
                {
                    'use_sim_time': not config.realtime,
                    'output_dir': str(incoming),
                    'camera_calibration_file': str(calibration),
                    'extra_topics': list(NERF_VIEW_TOPIC_TYPES) if nerf else [''],
                    'topic_types': _topic_types(nerf),
                    'min_free_bytes': int(config.min_free_bytes),
                    'chunk_period': 1.0,
                    'recover_on_start': False,
                    # A flat-out sim on a loaded machine outruns the recorder's executor: its
                    # keep-last queues overflow and drop views (not merely late). 500 per topic
                    # is a 5x margin; the memory is used only while the recorder lags.
                    'queue_depth': RECORDER_QUEUE_DEPTH,
                },
            ),
        ]
        return SimSession(
            nodes, domain_id, out / '.logs' / f'worker_{k}', use_sim_time=not config.realtime
        )

    serve_worker(
        k,
        jobs_q,
        out_q,
        start,
        lambda session: EpisodeCollector(session, config),
        lambda c: f'worker {k}: {c.successes} ok, {c.failures} failed',
    )


class EpisodeCollector:
    """Runs and records expert episodes on a started SimSession (see the module docstring)."""

    def __init__(self, session: SimSession, config: CollectConfig) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        self.session, self.config = session, config
        node = session.node
        self.agent = PreparedExpert(node, config.distractor_pool, config.counterpart)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.meta_pub = node.create_publisher(String, '/recorder/metadata', latched)
        self.nerf_views = int(config.nerf_views)
        self._nerf_images = 0  # colour images of keyframe sets received
        self._nerf_observation_images = 0  # ... and of observation sets
        if self.nerf_views:
            # Counts the colour images, which the sim publishes last per view (the pose first):
            # counting poses let a bag close while a view's images were still on their way.
            from sensor_msgs.msg import Image

            # Keep-last: a starved executor loses what overflows the queue, and a lost image is a
            # count never reached (the views "timed out" under load at depth 100). 2000 colour
            # images of 128x128 are ~100 MB at most, and only while this process lags.
            node.create_subscription(
                Image,
                NERF_COLOR_TOPIC,
                self._on_nerf_image,
                QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE),
            )
        self.successes = self.failures = 0
        # The recorder stamps messages with its clock: it must have /clock before an episode
        # (its sim-time diagnostics timer fires only then, with a non-zero stamp).
        self._recorder_clock = False
        self._recorder_received: dict[str, int] = {}  # topic -> messages the episode received
        from diagnostic_msgs.msg import DiagnosticArray

        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        session.wait(
            lambda: (
                self.agent.keyframes.connected()
                and self.agent.episode_pub.get_subscription_count() > 0
                and self.meta_pub.get_subscription_count() > 0
                and session.sim_now() > 0
                and self._recorder_clock
            ),
            float(config.start_timeout),
            'sim, trajectory and record',
        )
        session.sleep_sim(0.5)  # the recorder matches the camera publishers

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            if st.name != 'recorder: episode':
                continue
            if msg.header.stamp.sec or msg.header.stamp.nanosec:
                self._recorder_clock = True
            if st.message.startswith('recording'):
                # 'received N written M dropped D' per topic of the running episode
                self._recorder_received = {
                    kv.key: int(kv.value.split()[1])
                    for kv in st.values
                    if kv.value.startswith('received ')
                }

    def _on_nerf_image(self, msg) -> None:
        if msg.header.frame_id.startswith(OBSERVATION_SET_PREFIX):
            self._nerf_observation_images += 1
        else:
            self._nerf_images += 1

    def _metadata(self, values: dict) -> None:
        from std_msgs.msg import String

        self.meta_pub.publish(String(data=json.dumps(values)))

    def run(self, job: EpisodeJob) -> dict:
        """Record one expert episode; its index entry (kept) or failure entry (discarded)."""
        session, cfg = self.session, self.config
        out = Path(cfg.out)
        t_wall, t_sim = time.monotonic(), session.sim_now()
        base = {'index': job.index, 'task': job.task, 'variation': job.variation, 'seed': job.seed}
        plan = self.agent.prepare(job.task, job.variation, job.seed)
        noise = float(cfg.approach_noise)
        setup = {
            **base,
            'instruction': plan['instruction'],
            'episode_id': plan['episode_id'],
            'source': 'expert',
            'nerf_views': self.nerf_views,
            'nerf_observation_every': int(cfg.nerf_observation_every) if self.nerf_views else 0,
            'keyframes_planned': len(plan['keyframes']),
            'approach_noise': noise,
        }
        # The sim's echo, not the request: the bag says how its layout was really built.
        built_pool = plan.get('distractor_pool', [])
        if built_pool != list(cfg.distractor_pool):
            raise RuntimeError(
                f'the sim built {job.task} seed {job.seed} with distractor pool {built_pool}, '
                f'not the requested {list(cfg.distractor_pool)} (a sim without the option?)'
            )
        if built_pool:
            setup['distractor_pool'] = built_pool
        if bool(plan.get('counterpart')) != cfg.counterpart:
            raise RuntimeError(
                f'the sim built {job.task} seed {job.seed} with counterpart '
                f'{bool(plan.get("counterpart"))}, not the requested {cfg.counterpart}'
            )
        if cfg.counterpart:  # the layout's variation is `variation`, the instruction's this one
            setup['counterpart'] = True
            setup['instruction_variation'] = int(plan['instruction_variation'])
        self._metadata(setup)
        started = session.call_trigger('/recorder/start')
        if not started.success:
            raise RuntimeError(f'/recorder/start refused: {started.message}')
        self._recorder_received = {}  # counts of this episode only, from its diagnostics on
        # Merged into the open episode too, in case the setup reached the recorder after start.
        self._metadata(setup)
        nerf_before = self._nerf_images
        observation_before = self._nerf_observation_images
        # The first camera frames (the observation of keyframe 0) go into the bag first.
        session.sleep_sim(float(cfg.settle_time))
        result = self.agent.run(
            job.task,
            job.variation,
            job.seed,
            keyframe_timeout=float(cfg.keyframe_timeout),
            approach_noise=noise,
        )
        reached = sum(s == 'SUCCEEDED' for s in result.statuses)
        late = None
        if self.nerf_views and reached:
            try:
                self._wait_for_views(reached, nerf_before, observation_before)
            except WaitTimeout as exc:  # the graph works: this episode fails, not the worker
                late = str(exc)
        session.sleep_sim(float(cfg.settle_time))  # the frames at the last keyframe
        self._metadata(
            {
                'success': bool(result.success),
                'statuses': result.statuses,
                'approach_shifts': result.approach_shifts,
            }
        )
        time.sleep(0.2)  # the metadata message ahead of the stop request
        entry = IndexEntry(
            **base,
            instruction=result.instruction,
            keyframes=len(result.statuses),
            statuses=result.statuses,
            approach_shifts=result.approach_shifts,
            sim_seconds=round(session.sim_now() - t_sim, 3),
            wall_seconds=round(time.monotonic() - t_wall, 3),
        )
        if cfg.counterpart:
            entry.extra['instruction_variation'] = setup['instruction_variation']
        if not result.success or late:
            session.call_trigger('/recorder/discard')
            self.failures += 1
            entry.success = False
            entry.reason = (
                f'{late}: the recording is discarded'
                if late
                else f'expert failed: statuses {result.statuses}, last state '
                f'{json.dumps(result.last_state)[:300]}'
            )
            return entry.to_dict()
        stopped = session.call_trigger('/recorder/stop')
        # A kept episode lasts until its bag closed (under load the recorder answers late, and
        # the sim, faster than real time, runs on meanwhile: the bag holds that time too).
        entry.sim_seconds = round(session.sim_now() - t_sim, 3)
        entry.wall_seconds = round(time.monotonic() - t_wall, 3)
        summary = json.loads(stopped.message) if stopped.message.startswith('{') else {}
        problem = self._check_bag(stopped.success, summary, reached)
        if problem:
            shutil.rmtree(summary.get('path', ''), ignore_errors=True)
            self.failures += 1
            entry.success, entry.reason = False, problem
            return entry.to_dict()
        name = f'episode_{job.index:06d}_{job.task}_v{job.variation}_s{job.seed}'
        os.replace(summary['path'], out / name)
        self.successes += 1
        entry.path, entry.nerf_views = name, self.nerf_views
        entry.messages = {t: c['written'] for t, c in summary['topics'].items()}
        return entry.to_dict()

    def _wait_for_views(self, reached: int, nerf_before: int, observation_before: int) -> None:
        """Wait until the sim's ring views of `reached` keyframes are here and in the bag.

        WaitTimeout after nerf_timeout s (wall) per stage.
        """
        timeout = float(self.config.nerf_timeout)
        want = nerf_before + reached * self.nerf_views
        self.session.wait(lambda: self._nerf_images >= want, timeout, 'the NeRF views')
        # The recorder is another process and may be behind this one (a loaded machine):
        # stopping now would leave its last views out of the bag. It has recorded since
        # before `observation_before`, so it has at least the observation sets seen since.
        n = reached * self.nerf_views + self._nerf_observation_images - observation_before
        self.session.wait(
            lambda: all(self._recorder_received.get(t, 0) >= n for t in NERF_VIEW_TOPIC_TYPES),
            timeout,
            'the recorder to receive the NeRF views',
        )

    def _check_bag(self, complete: bool, summary: dict, reached: int) -> str:
        """'' when the closed bag is a usable demonstration, else why not."""
        from gnfactor_episodes.episode_bag import keyframe_view_count, read_episode_metadata

        if not complete or not summary.get('path'):
            return f'recorder: incomplete bag: {summary.get("reason", summary)}'
        counts = summary.get('topics', {})
        if counts.get(COLOR_TOPIC, {}).get('written', 0) == 0:
            return 'recorder: no camera frames in the bag'
        want = reached * self.nerf_views
        for topic in NERF_VIEW_TOPIC_TYPES if self.nerf_views else ():
            n = counts.get(topic, {}).get('written', 0)
            if n < want:
                return f'recorder: {topic} has {n} messages, want at least {want}'
        if self.nerf_views:
            # Observation sets come and go with the camera; every keyframe needs its own set.
            n = keyframe_view_count(summary['path'])
            if n != want:
                return f'recorder: {n} keyframe ring views in the bag, want {want}'
        meta = read_episode_metadata(summary['path'])
        if meta.get('success') is not True:
            return 'recorder: the success flag did not reach the bag metadata'
        return ''


class PreparedExpert(ExpertAgent):
    """ExpertAgent whose next run() uses an episode built beforehand by prepare().

    The recorder must start after the scene is built and before the first keyframe: prepare()
    builds and returns the plan (for the metadata), run() then executes that same episode.
    """

    _prepared: dict | None = None

    def prepare(self, task: str, variation: int, seed: int) -> dict:
        """Build (task, variation, seed) in the sim; its expert plan."""
        self._prepared = super().start(task, variation, seed)
        return self._prepared

    def start(self, task: str, variation: int, seed: int, timeout: float = 10.0) -> dict:
        """Return the prepared plan if it is this episode's, else build one (ExpertAgent.start)."""
        plan, self._prepared = self._prepared, None
        if plan is not None and (plan['task'], plan['variation'], plan['seed']) == (
            task,
            variation,
            seed,
        ):
            return plan
        return super().start(task, variation, seed, timeout)


# ------------------------------------------------------------------------------ command
def _parse(argv):
    ap = argparse.ArgumentParser(prog='collect', description=__doc__.splitlines()[0])
    ap.add_argument('--task', required=True, help='task name (`tasks` lists them)')
    ap.add_argument('--variations', type=int, nargs='+', help='variations (default: all)')
    ap.add_argument(
        '--episodes',
        type=int,
        required=True,
        help='demonstrations to keep (failed expert episodes are replaced)',
    )
    ap.add_argument(
        '--max-replacements',
        type=int,
        default=None,
        help='failed expert episodes replaced at most (default: --episodes; 0 keeps '
        'only the planned episodes that succeed)',
    )
    ap.add_argument('--out', required=True, help='new or empty output directory')
    ap.add_argument(
        '--resume',
        action='store_true',
        help='continue the interrupted collection in --out (same arguments)',
    )
    ap.add_argument(
        '--approach-noise',
        type=float,
        default=0.0,
        help="shift the expert's free-space approach keyframes by up to this many "
        'metres per axis (seeded; demonstrations that recover; default 0)',
    )
    ap.add_argument(
        '--distractor-pool',
        nargs='+',
        default=[],
        metavar='COLOUR',
        help='palette colours each layout draws a distractor from first (push_buttons: the '
        'colours the other collected instructions name, demonstrations with confusable '
        "distractors); default: the task's own layouts",
    )
    ap.add_argument(
        '--counterpart',
        action='store_true',
        help="with --distractor-pool: record each layout's counterpart, the same scene with the "
        'instruction naming its first pool distractor (a collection beside the pooled one '
        'shows every scene with two answers; push_buttons single-button variations)',
    )
    ap.add_argument('--seed', type=int, default=0, help='layout seed of episode 0 (+1 each)')
    ap.add_argument('--workers', type=int, default=1, help='worker graphs (one domain each)')
    ap.add_argument(
        '--domain-id',
        type=int,
        default=None,
        help='ROS_DOMAIN_ID of worker 0 (+1 per worker; default: $ROS_DOMAIN_ID or 40)',
    )
    ap.add_argument(
        '--nerf-views',
        type=int,
        default=0,
        help='ring views rendered at each keyframe (neural-field targets)',
    )
    ap.add_argument(
        '--nerf-every',
        type=int,
        default=10,
        help='with --nerf-views: the ring views also with every N-th camera frame, the '
        'observation-time field targets (data.field_views: observation; 0 = keyframes only)',
    )
    ap.add_argument('--camera-rate', type=float, default=10.0, help='input camera rate, Hz')
    ap.add_argument(
        '--settle-time',
        type=float,
        default=0.3,
        help='sim seconds recorded before the first and after the last keyframe',
    )
    ap.add_argument('--keyframe-timeout', type=float, default=60.0, help='per keyframe, wall s')
    ap.add_argument(
        '--nerf-timeout',
        type=float,
        default=30.0,
        help="wall s for an episode's ring views to arrive and reach the bag (else the episode "
        'fails and is replaced)',
    )
    ap.add_argument(
        '--realtime',
        action='store_true',
        help='pace the sim to the wall clock (the slow baseline of bench_collect)',
    )
    add_sim_speed_argument(ap)
    ap.add_argument('--min-free-mb', type=int, default=512, help="recorder's min free space")
    return ap.parse_args(argv)


def validate(args) -> tuple[list[int], Path]:
    """Variations and output directory of the arguments; UsageError on any bad value."""
    if args.episodes < 1:
        raise UsageError(f'--episodes must be >= 1, got {args.episodes}')
    if args.workers < 1:
        raise UsageError(f'--workers must be >= 1, got {args.workers}')
    if args.seed < 0:
        raise UsageError(f'--seed must be >= 0, got {args.seed}')
    if getattr(args, 'max_replacements', None) is not None and args.max_replacements < 0:
        raise UsageError(f'--max-replacements must be >= 0, got {args.max_replacements}')
    if getattr(args, 'nerf_timeout', 1.0) <= 0:
        raise UsageError(f'--nerf-timeout must be > 0 s, got {args.nerf_timeout}')
    noise = getattr(args, 'approach_noise', 0.0)
    if not math.isfinite(noise) or not 0.0 <= noise <= 0.1:
        raise UsageError(f'--approach-noise must be in [0, 0.1] m, got {noise}')
    if getattr(args, 'nerf_views', 0) < 0:
        raise UsageError(f'--nerf-views must be >= 0, got {args.nerf_views}')
    if getattr(args, 'nerf_every', 0) < 0:
        raise UsageError(f'--nerf-every must be >= 0, got {args.nerf_every}')
    replacements = getattr(args, 'max_replacements', None)
    planned = args.episodes + (args.episodes if replacements is None else replacements)
    try:  # demonstrations come from the train layouts only; validation and test stay unseen
        check_split(
            'train', range(args.seed, args.seed + planned), 'collect (with its replacements)'
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if getattr(args, 'camera_rate', 1.0) <= 0:
        raise UsageError(f'--camera-rate must be > 0 Hz, got {args.camera_rate}')
    variations = resolve_variations(args.task, args.variations)
    from xarm_sim_bridge.tasks import check_distractor_pool, get_task

    task = get_task(args.task)
    try:
        check_distractor_pool(task, getattr(args, 'distractor_pool', []))
    except ValueError as exc:
        raise UsageError(f'--distractor-pool: {exc}') from None
    if getattr(args, 'counterpart', False):
        try:
            for variation in variations:
                task.check_counterpart(variation, args.distractor_pool)
        except ValueError as exc:
            raise UsageError(f'--counterpart: {exc}') from None
    base = task.base_task
    if base:
        raise UsageError(
            f'{args.task} is a generalisation task of {base} (GNFactor Table 6): it is only '
            f'evaluated, never collected for training; collect {base} instead'
        )
    if getattr(args, 'resume', False):
        out = Path(args.out).expanduser().absolute()
        if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
            raise UsageError(f'--resume: --out {out} is not a writable directory')
        return variations, out
    out = check_output_dir(args.out)
    return variations, out


def main(argv: list[str] | None = None) -> int:
    """Collect; 0 when every episode ran, 1 on a worker error, 2 on bad arguments.

    "Every episode" includes failed expert episodes and their replacements. Fewer demonstrations
    than --episodes (the replacements ran out) is a warning, not an error.
    """
    args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        variations, out = validate(args)
        domain = default_domain(args)
        domain_ids(domain, min(args.workers, args.episodes))
    except UsageError as exc:
        print(f'collect: error: {exc}', file=sys.stderr)
        return 2
    index = CollectionIndex(
        task=args.task,
        variations=variations,
        requested=args.episodes,
        seed=args.seed,
        nerf_views=args.nerf_views,
        nerf_every=args.nerf_every if args.nerf_views else 0,
        camera_rate=args.camera_rate,
        max_replacements=args.episodes if args.max_replacements is None else args.max_replacements,
        approach_noise=args.approach_noise,
        distractor_pool=list(args.distractor_pool),
        counterpart=args.counterpart,
    )
    jobs = episode_plan(args.task, variations, args.episodes, args.seed)
    if args.resume:
        try:
            before = check_resumable(out, index)
        except UsageError as exc:
            print(f'collect: error: {exc}', file=sys.stderr)
            return 2
        index.episodes, index.failed = before.episodes, before.failed
        jobs, index.replaced = resume_jobs(before)
        _drop_unfinished(out, index)
        print(
            f'collect: resuming {out}: {len(index.episodes)} kept, {len(index.failed)} '
            f'discarded, {len(jobs)} to run',
            file=sys.stderr,
        )
    out.mkdir(parents=True, exist_ok=True)
    quota = DemonstrationQuota(
        args.episodes,
        args.seed,
        index.max_replacements,
        kept=len(index.episodes),
        replaced=index.replaced,
    )
    index_path = out / INDEX_NAME
    write_collection_index(index_path, index)
    config = CollectConfig(
        out=str(out),
        nerf_views=args.nerf_views,
        nerf_observation_every=args.nerf_every if args.nerf_views else 0,
        camera_rate=args.camera_rate,
        settle_time=args.settle_time,
        keyframe_timeout=args.keyframe_timeout,
        nerf_timeout=args.nerf_timeout,
        approach_noise=args.approach_noise,
        min_free_bytes=args.min_free_mb << 20,
        distractor_pool=tuple(args.distractor_pool),
        counterpart=args.counterpart,
        realtime=args.realtime,
        max_speed=args.sim_speed,
    )
    t0 = time.monotonic()
    scheduled, finished = len(jobs), 0

    def on_result(result: dict) -> list[EpisodeJob]:
        nonlocal scheduled, finished
        entry = IndexEntry.from_dict(result)
        index.add(entry)
        job = EpisodeJob(entry.index, entry.task, entry.variation, entry.seed)
        more = quota.on_result(job, bool(entry.success))
        index.replaced = quota.replaced
        write_collection_index(index_path, index)
        finished += 1
        scheduled += len(more)
        return more

    errors = run_pool(_collect_worker, config, jobs, args.workers, domain, on_result, 'collect')
    wall = time.monotonic() - t0
    index.errors = errors
    index.complete = not errors and finished == scheduled
    write_collection_index(index_path, index)
    if index.complete:  # failed runs keep their logs and unfinished bags for a post-mortem
        shutil.rmtree(out / '.incoming', ignore_errors=True)
        shutil.rmtree(out / '.interrupted', ignore_errors=True)
    sim = sum(e.sim_seconds for e in index.episodes + index.failed)
    print(
        json.dumps(
            {
                'out': str(out),
                'episodes': len(index.episodes),
                'failed': len(index.failed),
                'complete': index.complete,
                'wall_seconds': round(wall, 1),
                'sim_seconds': round(sim, 1),
                'episodes_per_minute': round(
                    60 * (len(index.episodes) + len(index.failed)) / max(wall, 1e-9), 2
                ),
            }
        )
    )
    for e in errors:
        print(f'collect: error: {e}', file=sys.stderr)
    if index.complete and len(index.episodes) < args.episodes:
        print(
            f'collect: warning: {len(index.episodes)} of {args.episodes} demonstrations kept: '
            f'{len(index.failed)} expert episodes failed and --max-replacements '
            f'{quota.max_replacements} ran out',
            file=sys.stderr,
        )
    return 0 if index.complete else 1


def _drop_unfinished(out: Path, index: CollectionIndex) -> None:
    """Remove what an interrupted run left unfinished in `out`.

    That is .incoming (the killed run's partial bags: renamed .interrupted, kept for a post-mortem
    until the collection completes), and bags moved into place whose index entry was never
    written (their episodes run again, on the same layouts).
    """
    if (out / '.incoming').exists():
        shutil.rmtree(out / '.interrupted', ignore_errors=True)
        os.replace(out / '.incoming', out / '.interrupted')
    kept = {e.path for e in index.episodes}
    for bag in sorted(out.glob('episode_*')):
        if bag.is_dir() and bag.name not in kept:
            print(
                f'collect: removing {bag.name}: not in {INDEX_NAME} (it runs again)',
                file=sys.stderr,
            )
            shutil.rmtree(bag)


if __name__ == '__main__':
    sys.exit(main())
