"""`ros2 run gnfactor_bringup evaluate --task T --episodes N --agent expert|policy --seeds S`.

Runs episodes through the ROS graph (per worker: `sim` faster than real time, `trajectory`; for
the policy also `voxelizer` and `act` with --checkpoint) and reports the success rate per task
and variation as mean +- std over the S evaluation seeds (GNFactor's Tables 7/8 form): each seed
s runs N episodes per variation with layout seeds `--seed + 1000 s + i`, or with
`--episodes-per-task N` N episodes per task whose variations take turns (episode i: the
(i mod V)-th variation; RLBench's protocol, for tasks with many variations). `--split validation`
(choosing steps and settings) or `--split test` (reporting) starts at that range's first seed
and refuses layout seeds outside it (gnfactor_bringup.layout_splits). Writes results.json
and results.md in --out (optionally a GIF of each episode's camera stream with --gif); with
--record-card a complete policy run also goes into the checkpoint's model card (card.json).

Success is the sim's /sim/task_state flag of the episode. The expert agent runs the sim's
scripted keyframes; the policy is driven by the instruction the sim publishes at the episode
start (`act` starts on /gnfactor/instruction) and the episode ends when `act` reports it
finished on /gnfactor/policy/episode, the task succeeds, or --episode-timeout passes.

results.json is rewritten after every episode (`"complete": false` until the run has ended),
so a killed evaluation keeps what it finished. `--resume` continues it in the same --out: its
results.json must come from an evaluate with the same settings (episode plan, agent, the
checkpoint's weights, budget, timeouts, camera rate, sim speed); kept episodes are not run again.

A bad task, variation, output path or checkpoint prints an error and exits 2, writing nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from gnfactor_common.contract import KEYFRAME_BUDGET, POLICY_EPISODE
from gnfactor_common.qos import event_history
from gnfactor_episodes.collection_index import write_json_atomic

from .graph import GraphError, checkpoint_grid, sim_policy_nodes
from .layout_splits import SPLITS, check_split, splits_of
from .process_graph import executable_path
from .sim_workers import (
    EpisodeJob,
    SimSession,
    SimWorkerConfig,
    UsageError,
    add_sim_speed_argument,
    check_output_dir,
    default_domain,
    domain_ids,
    resend_until_answered,
    resolve_variations,
    run_pool,
    serve_worker,
    sim_nodes,
)

SEED_STRIDE = 1000


@dataclass
class EvaluateConfig(SimWorkerConfig):
    """An evaluate worker's settings.

    agent ('expert' or 'policy'), gif (record the camera), checkpoint (policy), keyframe_timeout
    (wall s per keyframe: the expert's; with the policy, the wait for the episode's last keyframe
    to end before the next episode), episode_timeout (policy, wall s), keyframe_budgets (policy:
    keyframes per episode of each task, set on act before the task's episodes), verbose (print
    act's keyframes).
    """

    agent: str = 'expert'
    gif: bool = False
    checkpoint: str = ''
    keyframe_timeout: float = 60.0
    episode_timeout: float = 300.0
    keyframe_budgets: dict[str, int] = field(default_factory=dict)
    precision: str = 'fp32'  # act's, resolved (not 'auto'): it can change outcomes
    verbose: bool = False


def budget_record(budgets: Mapping[str, int]) -> int | dict[str, int] | None:
    """Return the keyframe budget results.json records: one number when every task has it."""
    if not budgets:
        return None
    values = set(budgets.values())
    return next(iter(values)) if len(values) == 1 else dict(budgets)


def evaluation_plan(
    tasks: dict[str, list[int]], episodes: int, seeds: int, seed: int, per_task: bool = False
) -> list[EpisodeJob]:
    """Every task x evaluation seed s x episode i, with layout seed seed + 1000 s + i.

    `episodes` per (task, variation) and seed, or with `per_task` per task and seed, episode i
    then taking the task's (i mod V)-th variation.
    """
    jobs = []
    for task, variations in tasks.items():
        for s in range(seeds):
            if per_task:
                runs = [(variations[i % len(variations)], i) for i in range(episodes)]
            else:
                runs = [(v, i) for v in variations for i in range(episodes)]
            for v, i in runs:
                jobs.append(EpisodeJob(len(jobs), task, v, seed + SEED_STRIDE * s + i, s))
    return jobs


def summarise(results: Sequence[dict], seeds: int) -> dict:
    """Success rate per (task, variation) and per task: per-seed rates, mean and std (%).

    std is the population standard deviation of the per-seed rates (0 with one seed).
    """

    def stats(rows: list[dict]) -> dict:
        per_seed = []
        for s in range(seeds):
            group = [r['success'] for r in rows if r['group'] == s]
            per_seed.append(100.0 * float(np.mean(group)) if group else float('nan'))
        rates = np.array(per_seed)
        return {
            'per_seed': [round(r, 2) for r in per_seed],
            'mean': round(float(np.nanmean(rates)), 2),
            'std': round(float(np.nanstd(rates)), 2),
            'episodes': len(rows),
        }

    out: dict = {}
    for task in dict.fromkeys(r['task'] for r in results):
        rows = [r for r in results if r['task'] == task]
        variations = {}
        for v in sorted({r['variation'] for r in rows}):
            vr = [r for r in rows if r['variation'] == v]
            variations[str(v)] = {'instruction': vr[0].get('instruction', ''), **stats(vr)}
        out[task] = {'all': stats(rows), 'variations': variations}
    return out


def markdown(summary: dict, agent: str, seeds: int, episodes: int, per_task: bool = False) -> str:
    """Return the success table in Markdown (mean +- std over seeds, %)."""
    lines = [
        f'# Evaluation: {agent}',
        '',
        f'Success rate (%), mean +- std over {seeds} seed(s), {episodes} episode(s) per '
        + ('task and seed (its variations in turn).' if per_task else 'variation and seed.'),
        '',
        '| task | variation | instruction | success % | per seed | episodes |',
        '|---|---|---|---|---|---|',
    ]
    for task, t in summary.items():
        for v, s in t['variations'].items():
            lines.append(
                f'| {task} | {v} | {s["instruction"]} | {s["mean"]:.1f} +- '
                f'{s["std"]:.1f} | {", ".join(f"{x:.0f}" for x in s["per_seed"])} | '
                f'{s["episodes"]} |'
            )
        a = t['all']
        lines.append(
            f'| **{task}** | all | | **{a["mean"]:.1f} +- {a["std"]:.1f}** | '
            f'{", ".join(f"{x:.0f}" for x in a["per_seed"])} | {a["episodes"]} |'
        )
    return '\n'.join(lines) + '\n'


def table8(results: Sequence[dict], seeds: int) -> str:
    """Return successes out of N per task and evaluation seed, GNFactor's Table 8 form (Markdown).

    One row per task: each seed's `successes/episodes` (all its variations together), then the
    success rate mean +- std over the seeds (%).
    """
    lines = [
        '| task | ' + ' | '.join(f'seed {s}' for s in range(seeds)) + ' | success % |',
        '|---|' + '---|' * seeds + '---|',
    ]
    for task in dict.fromkeys(r['task'] for r in results):
        cells, rates = [], []
        for s in range(seeds):
            group = [bool(r['success']) for r in results if r['task'] == task and r['group'] == s]
            cells.append(f'{sum(group)}/{len(group)}')
            if group:
                rates.append(100.0 * sum(group) / len(group))
        mean = float(np.mean(rates)) if rates else float('nan')
        std = float(np.std(rates)) if rates else float('nan')
        lines.append(f'| {task} | ' + ' | '.join(cells) + f' | {mean:.1f} +- {std:.1f} |')
    return '\n'.join(lines) + '\n'


def failures(results: Sequence[dict], width: int = 160) -> str:
    """Return the failed episodes in Markdown, each with how the task was left ('' if none).

    One row per failed episode in plan order: task, variation, layout seed, instruction, how it
    ended (`end`: act's finish reason, or the expert's keyframe statuses) and `final_state`, the
    task's own /sim/task_state fields after the last motion settled (push_buttons: the colours
    pressed, in order), cut to `width` characters. Rows written before `final_state` existed
    show '-'.
    """
    failed = sorted((r for r in results if not r['success']), key=lambda r: r['index'])
    if not failed:
        return ''
    lines = [
        '| task | variation | seed | instruction | end | final task state |',
        '|---|---|---|---|---|---|',
    ]
    for r in failed:
        end = r.get('end') or ', '.join(r.get('statuses', [])) or '-'
        state = r.get('final_state')
        text = '-' if state is None else json.dumps(state, separators=(', ', ': '))
        if len(text) > width:
            text = text[: width - 3] + '...'
        lines.append(
            f'| {r["task"]} | {r["variation"]} | {r["seed"]} | {r.get("instruction", "")} | '
            f'{end} | {text} |'
        )
    return '\n'.join(lines) + '\n'


# ------------------------------------------------------------------------------ worker
class EpisodeEvaluator:
    """Runs evaluation episodes on a started SimSession."""

    def __init__(self, session: SimSession, config: EvaluateConfig) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image
        from std_msgs.msg import String

        from .expert_agent import ExpertAgent

        self.session, self.config = session, config
        node = session.node
        self.agent = ExpertAgent(node)
        self._lock = threading.Lock()
        self._frames: list[np.ndarray] | None = None
        self._policy_events: list[dict] = []
        self._success: set[str] = set()
        self.successes = 0
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(String, '/sim/task_state', self._on_state, reliable)
        if config.gif:
            node.create_subscription(
                Image,
                '/camera/camera/color/image_raw',
                self._on_image,
                QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE),
            )
        if config.agent == 'policy':
            latched = QoSProfile(
                depth=1,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            )
            self.instruction_pub = node.create_publisher(String, '/gnfactor/instruction', latched)
            # Transient local as act publishes it: act's writer can match this reader only after
            # an episode's 'started' went out (discovery is not symmetric; seen under load:
            # the episode's events were then never matched to it and it timed out).
            node.create_subscription(String, POLICY_EPISODE, self._on_policy, event_history())
            from rclpy.parameter_client import AsyncParameterClient

            # act's keyframe_budget, set (standard parameter services) to each task's own.
            self._act_parameters = AsyncParameterClient(node, 'act')
            self._act_budget = max(config.keyframe_budgets.values(), default=KEYFRAME_BUDGET)
        policy = config.agent == 'policy'
        # With the policy, also wait until act's event publisher has matched ours: events sent
        # before that (the first keyframe's) would be lost to this volatile subscription.
        session.wait(
            lambda: (
                self.agent.keyframes.connected()
                and self.agent.episode_pub.get_subscription_count() > 0
                and session.sim_now() > 0
                and (not policy or node.count_publishers('/gnfactor/policy/episode') > 0)
            ),
            float(config.start_timeout),
            'sim and trajectory' + (' and act' if config.agent == 'policy' else ''),
        )
        session.sleep_sim(0.5)

    def _on_state(self, msg) -> None:
        try:
            doc = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(doc, dict) and doc.get('success') is True:
            with self._lock:
                self._success.add(str(doc.get('episode_id')))

    def _on_policy(self, msg) -> None:
        try:
            doc = json.loads(msg.data)
        except ValueError:
            self.session.node.get_logger().warn(
                '/gnfactor/policy/episode: not JSON; ignored', throttle_duration_sec=5.0
            )
            return
        if self.config.verbose and isinstance(doc, dict):
            print(describe_policy_event(doc), flush=True)
        with self._lock:
            self._policy_events.append(doc if isinstance(doc, dict) else {'value': doc})

    def _on_image(self, msg) -> None:
        frames = self._frames
        if (
            frames is not None
            and msg.encoding == 'rgb8'
            and len(msg.data) == msg.height * msg.width * 3
        ):
            frames.append(
                (
                    msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                    np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, 3),
                )
            )

    def run(self, job: EpisodeJob) -> dict:
        """One episode; {task, variation, seed, group, success, instruction, ...}."""
        out = Path(self.config.out)
        t0, sim0 = time.monotonic(), self.session.sim_now()
        self._frames = [] if self.config.gif else None
        if self.config.agent == 'expert':
            r = self.agent.run(
                job.task,
                job.variation,
                job.seed,
                keyframe_timeout=float(self.config.keyframe_timeout),
            )
            row = {
                'instruction': r.instruction,
                'success': bool(r.success),
                'keyframes': len(r.statuses),
                'statuses': r.statuses,
                'final_state': self.agent.task_fields(r.episode_id),
            }
        else:
            row = self._run_policy(job)
        frames, self._frames = self._frames, None
        self.successes += bool(row['success'])
        row.update(
            index=job.index,
            task=job.task,
            variation=job.variation,
            seed=job.seed,
            group=job.group,
            sim_seconds=round(self.session.sim_now() - sim0, 3),
            wall_seconds=round(time.monotonic() - t0, 3),
        )
        if frames:
            from PIL import Image as PILImage

            gif = out / 'gifs' / f'{job.task}_v{job.variation}_seed{job.seed}.gif'
            gif.parent.mkdir(parents=True, exist_ok=True)
            images = [PILImage.fromarray(f) for _, f in frames]
            images[0].save(
                gif,
                save_all=True,
                append_images=images[1:],
                duration=gif_durations_ms([t for t, _ in frames], self.config.camera_rate),
                loop=0,
            )
            row['gif'] = str(gif.relative_to(out))
        return row

    def _set_act_budget(self, budget: int, timeout: float = 30.0) -> None:
        """Set act's keyframe_budget (counted from act's next episode); RuntimeError if refused."""
        from rclpy.parameter import Parameter

        if budget == self._act_budget:
            return
        self.session.wait(
            lambda: self._act_parameters.services_are_ready(), timeout, "act's parameter services"
        )
        # Setting it is idempotent, so it may be sent again (see resend_until_answered).
        future = resend_until_answered(
            self.session.wait,
            lambda: self._act_parameters.set_parameters(
                [Parameter('keyframe_budget', value=budget)]
            ),
            "act's answer to keyframe_budget",
            timeout,
        )
        (result,) = future.result().results
        if not result.successful:
            raise RuntimeError(f'act refused keyframe_budget {budget}: {result.reason}')
        self._act_budget = budget

    def _run_policy(self, job: EpisodeJob) -> dict:
        self._end_act_episode()  # a stale act episode would take the new instruction for its end
        budget = int(self.config.keyframe_budgets.get(job.task, self._act_budget))
        self._set_act_budget(budget)
        with self._lock:
            seen = len(self._policy_events)
        plan = self.agent.start(job.task, job.variation, job.seed)  # the sim publishes the
        episode_id = plan['episode_id']  # instruction: act starts
        deadline = time.monotonic() + float(self.config.episode_timeout)
        reason = 'timeout'
        while time.monotonic() < deadline:
            with self._lock:
                events = own_episode(self._policy_events[seen:], plan['instruction'])
                success = episode_id in self._success
            started = [e for e in events if e.get('event') == 'started']
            if started and started[0].get('budget') not in (None, budget):
                raise RuntimeError(
                    f"act started {job.task}'s episode with a budget of {started[0]['budget']} "
                    f'keyframes, not its {budget}'
                )
            finished = [e for e in events if e.get('event') == 'finished']
            if finished:
                reason = str(finished[-1].get('reason', 'finished'))
                break
            if success:
                reason = 'success'
                break
            if self.session.graph.failed():
                raise RuntimeError(f'node(s) exited: {self.session.graph.failed()}')
            time.sleep(0.05)
        if reason in ('success', 'timeout'):
            self._end_act_episode()
        with self._lock:
            events = own_episode(self._policy_events[seen:], plan['instruction'])
        self._wait_for_motion(last_keyframe_stamp(events))
        self.session.sleep_sim(0.5)  # the last motion settles before success is read
        with self._lock:
            success = episode_id in self._success
            events = own_episode(self._policy_events[seen:], plan['instruction'])
        return {
            'instruction': plan['instruction'],
            'success': success,
            'end': reason,
            # read after the settle, as success is: the task as the last motion left it
            'final_state': self.agent.task_fields(episode_id),
            **episode_trace(events),
        }

    def _wait_for_motion(self, stamp: tuple[int, int] | None) -> None:
        """Wait for the final status of act's last keyframe (stamp): the arm is at rest then.

        The sim reports success the moment the task state holds, often halfway through the
        last keyframe's motion. Building the next episode then would reset the arm and the
        gripper under a running trajectory (seen under load: a closing gripper reset to open
        read as a grasp, and every later episode of that worker failed).
        """
        if stamp is None:
            return
        timeout = float(self.config.keyframe_timeout)
        status = self.agent.keyframes.wait(stamp, timeout)
        if status == 'TIMEOUT':
            raise RuntimeError(
                f"keyframe {stamp[0]}.{stamp[1]:09d} (the episode's last) had no final status "
                f'on /gnfactor/keyframe/status within {timeout:.0f} s (--keyframe-timeout); '
                'the next episode would reset the arm under a running motion'
            )

    def _end_act_episode(self, timeout: float = 10.0) -> None:
        """End act's running episode (an empty instruction) and wait until act says so."""
        with self._lock:
            running = active_episode(self._policy_events)
        if running is None:
            return
        from std_msgs.msg import String

        self.instruction_pub.publish(String(data=''))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if active_episode(self._policy_events) != running:
                    return
            time.sleep(0.02)
        raise RuntimeError(
            f"act's episode {running} did not end within {timeout:.0f} s of an empty instruction"
        )


def own_episode(events: Sequence[dict], instruction: str) -> list[dict]:
    """Return the events of the first act episode started with `instruction` in `events`.

    `events` is act's /gnfactor/policy/episode stream since the instruction went out; [] before the
    episode starts. Events of other episodes (an earlier one ending with 'new instruction') are
    left out.
    """
    number = next(
        (
            e.get('episode')
            for e in events
            if e.get('event') == 'started' and e.get('instruction') == instruction
        ),
        None,
    )
    if number is None:
        return []
    return [e for e in events if e.get('episode') == number]


def active_episode(events: Sequence[dict]) -> int | None:
    """Return the number of act's episode that started and has not finished yet, or None."""
    running = None
    for e in events:
        if e.get('event') == 'started':
            running = e.get('episode')
        elif e.get('event') == 'finished' and e.get('episode') == running:
            running = None
    return running


def last_keyframe_stamp(events: Sequence[dict]) -> tuple[int, int] | None:
    """Return the header stamp (sec, nanosec) of the last keyframe act published in `events`.

    None when it published none, or when the event carries no valid stamp.
    """
    for e in reversed(events):
        if e.get('event') != 'keyframe':
            continue
        stamp = e.get('stamp')
        if (
            isinstance(stamp, (list, tuple))
            and len(stamp) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in stamp)
        ):
            return int(stamp[0]), int(stamp[1])
        return None
    return None


def episode_trace(events: Sequence[dict]) -> dict:
    """Return what `act` did in one episode, from its /gnfactor/policy/episode events.

    Each keyframe (index, TCP position in link_base (m), quaternion (x, y, z, w), gripper,
    ignore_collisions, latency ms) and each keyframe's SUCCEEDED/ABORTED outcome.
    """
    keys = (
        'index',
        'position',
        'quaternion',
        'gripper_open',
        'ignore_collisions',
        'latency_ms',
        'inference_ms',
        'latency_wall_ms',
        'observation_wait_wall_ms',
    )
    keyframes = [{k: e[k] for k in keys if k in e} for e in events if e.get('event') == 'keyframe']
    finished = [e for e in events if e.get('event') == 'finished']
    outcomes = list(finished[-1].get('outcomes', [])) if finished else []
    for kf, outcome in zip(keyframes, outcomes):
        kf['outcome'] = outcome
    return {'keyframes': keyframes, 'outcomes': outcomes}


def gif_durations_ms(stamps: Sequence[float], camera_rate: float) -> list[int]:
    """Return per-frame GIF durations (ms) from the frames' stamps (s, sim time).

    The GIF then plays at the episode's own pace even when a loaded evaluator received only some of
    the frames; the last frame (and any with a missing or backward stamp) lasts one camera period.
    """
    period = 1000.0 / camera_rate
    gaps = [1000.0 * (b - a) for a, b in zip(stamps, stamps[1:])]
    return [int(round(g)) if 0 < g < 60_000 else int(round(period)) for g in gaps] + [
        int(round(period))
    ]


def describe_policy_event(doc: dict) -> str:
    """One line for an `act` episode event (started / keyframe / finished / refused)."""
    if doc.get('event') == 'keyframe':
        p = ', '.join(f'{v:+.3f}' for v in doc.get('position', []))
        timing = f'inference {doc.get("inference_ms", 0):.0f} ms'
        if doc.get('latency_wall_ms') is not None:
            timing += f', published {doc["latency_wall_ms"]:.0f} ms (wall) after its cloud arrived'
        if doc.get('observation_wait_wall_ms') is not None:
            timing += (
                f', which came {doc["observation_wait_wall_ms"]:.0f} ms (wall) after the '
                'previous keyframe ended'
            )
        timing += f"; {doc.get('latency_ms', 0):.0f} ms on the ROS clock from the cloud's stamp"
        return (
            f'  keyframe {doc.get("index")}: TCP ({p}) m, gripper '
            f'{"open" if doc.get("gripper_open") else "closed"}, ignore_collisions '
            f'{int(bool(doc.get("ignore_collisions")))}: {timing}'
        )
    if doc.get('event') == 'finished':
        return f'  act: episode finished ({doc.get("reason", "?")})'
    return f'  act: {json.dumps(doc)}'


def _evaluate_worker(k: int, domain_id: int, config: EvaluateConfig, jobs_q, out_q) -> None:
    """Worker process: one graph, then its episodes."""
    out = Path(config.out)

    def start() -> SimSession:
        work = out / '.work' / f'worker_{k}'
        work.mkdir(parents=True, exist_ok=True)
        calibration = work / 'camera_calibration.yaml'
        if config.agent == 'policy':
            nodes = sim_policy_nodes(
                config.checkpoint,
                calibration,
                realtime=False,
                max_speed=float(config.max_speed),
                camera_rate=float(config.camera_rate),
                # The largest; each task's own is set before its episodes (EpisodeEvaluator).
                keyframe_budget=max(config.keyframe_budgets.values(), default=KEYFRAME_BUDGET),
                precision=config.precision,
            )
        else:
            nodes = sim_nodes(config, calibration)
        return SimSession(nodes, domain_id, out / '.logs' / f'worker_{k}')

    serve_worker(
        k,
        jobs_q,
        out_q,
        start,
        lambda session: EpisodeEvaluator(session, config),
        lambda e: f'worker {k}: {e.successes} success',
    )


# ------------------------------------------------------------------------------ command
def _parse(argv):
    ap = argparse.ArgumentParser(prog='evaluate', description=__doc__.splitlines()[0])
    ap.add_argument('--task', required=True, nargs='+', help='task name(s)')
    ap.add_argument(
        '--variations', type=int, nargs='+', help='variations (default: all of each task)'
    )
    count = ap.add_mutually_exclusive_group(required=True)
    count.add_argument('--episodes', type=int, help='per variation and seed')
    count.add_argument(
        '--episodes-per-task',
        type=int,
        help="per task and seed, the task's variations in turn (instead of --episodes)",
    )
    ap.add_argument('--agent', choices=('expert', 'policy'), default='expert')
    ap.add_argument('--checkpoint', help='checkpoint directory (--agent policy)')
    ap.add_argument('--seeds', type=int, default=3, help='evaluation seeds (mean +- std)')
    ap.add_argument(
        '--seed',
        type=int,
        default=None,
        help="first layout seed (default: --split's first, else 100000, the validation "
        "layouts, away from collect's)",
    )
    ap.add_argument('--out', required=True, help='new or empty results directory')
    ap.add_argument(
        '--resume',
        action='store_true',
        help='continue the interrupted evaluation in --out (same arguments; kept episodes are '
        'not run again)',
    )
    ap.add_argument('--gif', action='store_true', help='a GIF of each episode (camera)')
    ap.add_argument('--workers', type=int, default=1)
    ap.add_argument(
        '--domain-id',
        type=int,
        default=None,
        help='ROS_DOMAIN_ID of worker 0 (+1 per worker; default: $ROS_DOMAIN_ID or 40)',
    )
    ap.add_argument('--camera-rate', type=float, default=10.0, help='camera rate, Hz')
    # Paced to real time on /clock: act's inference then gets the CPU a flat-out sim would take
    # (bench_evaluate_speed, 2 workers: 17 % less wall time, the same outcomes per episode).
    add_sim_speed_argument(ap, default=1.0)
    ap.add_argument(
        '--keyframe-timeout',
        type=float,
        default=60.0,
        help="wall s per keyframe: the expert's, and the policy's last before the next episode",
    )
    ap.add_argument('--episode-timeout', type=float, default=300.0, help='policy, wall s')
    ap.add_argument(
        '--keyframe-budget',
        type=int,
        default=None,
        help=f"policy: keyframes per episode (default: the tasks' keyframe_budget, `tasks "
        f'--json`: {KEYFRAME_BUDGET}, more for put_in_drawer and stack_blocks)',
    )
    ap.add_argument(
        '--precision',
        choices=('auto', 'fp32', 'bf16'),
        default='auto',
        help="policy: act's precision (default auto: bf16 where this CPU runs it natively, else "
        'fp32; recorded resolved)',
    )
    ap.add_argument('--verbose', action='store_true', help="print act's keyframes as they come")
    ap.add_argument(
        '--table8',
        action='store_true',
        help="also print successes out of N per task and seed (GNFactor's Table 8 form)",
    )
    ap.add_argument(
        '--record-card',
        action='store_true',
        help="policy: append this run's success table and layout seeds to the checkpoint's "
        'model card (card.json, README.md)',
    )
    ap.add_argument(
        '--split',
        choices=tuple(SPLITS),
        default=None,
        help='the layouts: validation (to choose checkpoints and settings on), test (to report '
        "on; no choice may see them) or train (the demonstrations' range); every layout seed "
        'must lie in its range (gnfactor_bringup.layout_splits). --record-card needs '
        'validation or test',
    )
    return ap.parse_args(argv)


def validate(args) -> tuple[dict[str, list[int]], Path]:
    """{task: variations} and the output directory; UsageError on any bad value.

    Sets args.per_task, and args.episodes to the episodes per variation or per task (and seed).
    """
    args.per_task = args.episodes is None
    if args.per_task:
        args.episodes = args.episodes_per_task
    if args.seed is None:
        args.seed = SPLITS[args.split or 'validation'][0]
    for name, value, low in (
        ('--episodes-per-task' if args.per_task else '--episodes', args.episodes, 1),
        ('--seeds', args.seeds, 1),
        ('--workers', args.workers, 1),
        ('--seed', args.seed, 0),
    ):
        if value < low:
            raise UsageError(f'{name} must be >= {low}, got {value}')
    if args.episodes > SEED_STRIDE:
        raise UsageError(
            f'--episodes{"-per-task" if args.per_task else ""} must be <= {SEED_STRIDE} '
            f'(seed group s starts at --seed + '
            f'{SEED_STRIDE} s), got {args.episodes}'
        )
    if args.split:
        seeds = [
            args.seed + SEED_STRIDE * s + i for s in range(args.seeds) for i in range(args.episodes)
        ]
        try:
            check_split(args.split, seeds, f'evaluate --split {args.split}')
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.camera_rate <= 0:
        raise UsageError(f'--camera-rate must be > 0 Hz, got {args.camera_rate}')
    tasks = {t: resolve_variations(t, args.variations) for t in dict.fromkeys(args.task)}
    if args.agent == 'policy':  # resolved here, so that results.json says which it was
        from gnfactor_policy.policy_runner import resolve_precision

        args.precision = resolve_precision('cpu', args.precision)
    if args.keyframe_budget is not None and args.keyframe_budget < 1:
        raise UsageError(f'--keyframe-budget must be >= 1, got {args.keyframe_budget}')
    from xarm_sim_bridge.tasks import get_task

    # Each task's episodes get its own budget (act's keyframe_budget is set between episodes),
    # so a multi-task run scores each task as a run of that task alone would.
    args.keyframe_budgets = {t: args.keyframe_budget or get_task(t).keyframe_budget for t in tasks}
    if args.agent == 'policy':
        if not args.checkpoint:
            raise UsageError('--agent policy needs --checkpoint DIR')
        ckpt = Path(args.checkpoint).expanduser()
        if not (ckpt / 'manifest.json').is_file() or not (ckpt / 'model.safetensors').is_file():
            raise UsageError(
                f'--checkpoint {ckpt}: not a checkpoint directory (manifest.json '
                f'and model.safetensors expected)'
            )
        try:
            executable_path('gnfactor_policy', 'act')
            executable_path('gnfactor_perception', 'voxelizer')
        except Exception as exc:  # noqa: BLE001 - PackageNotFoundError or FileNotFoundError
            raise UsageError(f'--agent policy: {exc}') from None
    elif args.checkpoint:
        raise UsageError('--checkpoint is only used with --agent policy')
    if args.record_card:
        if args.agent != 'policy':
            raise UsageError('--record-card records into a checkpoint: use it with --agent policy')
        if args.split not in ('validation', 'test'):
            raise UsageError(
                '--record-card needs --split validation (layouts a choice was made on) or '
                '--split test (layouts no choice saw)'
            )
        checkpoint_card(args.checkpoint, required=True)
    if args.resume:
        out = Path(args.out).expanduser().absolute()
        if not (out / 'results.json').is_file():
            raise UsageError(f'--resume: {out / "results.json"} does not exist (nothing to resume)')
        return tasks, out
    return tasks, check_output_dir(args.out)


def run_settings(config: EvaluateConfig, jobs: Sequence[EpisodeJob]) -> dict:
    """Return what decides an evaluation's outcomes: a resumed run must agree on all of it.

    The episode plan ([index, task, variation, layout seed, seed group] each), the agent, the
    checkpoint's weights (by sha256, not by path: a carried run sits elsewhere), the keyframe
    budget, the timeouts (wall s), the camera rate (Hz) and the sim's speed. Not the workers.
    """
    sha = None
    if config.checkpoint:
        sha = json.loads((Path(config.checkpoint) / 'manifest.json').read_text()).get(
            'model_sha256'
        )
    return {
        'jobs': [[j.index, j.task, j.variation, j.seed, j.group] for j in jobs],
        'agent': config.agent,
        'checkpoint_sha256': sha,
        'keyframe_budget': budget_record(config.keyframe_budgets)
        if config.agent == 'policy'
        else None,
        'keyframe_timeout': config.keyframe_timeout,
        'episode_timeout': config.episode_timeout if config.agent == 'policy' else None,
        'precision': config.precision if config.agent == 'policy' else None,
        'camera_rate': config.camera_rate,
        'sim_speed': config.max_speed,
    }


def check_resumable(path: Path, settings: dict) -> tuple[list[dict], float, bool]:
    """Return an evaluation's finished episodes, its wall s so far and whether it is complete.

    `path`: its results.json. UsageError when it was made with other settings (`run_settings`)
    or is not readable.
    """
    try:
        doc = json.loads(path.read_text())
        before = doc['settings']
        kept = doc['episodes']
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f'--resume: {path} is not a resumable results.json ({exc!r})') from None
    for key, now in settings.items():
        if before.get(key) != now:
            what = (
                'another episode plan (--task, --variations, --episodes, --seeds or --seed)'
                if key == 'jobs'
                else f'{key} {before.get(key)!r}, this run asks for {now!r}'
            )
            raise UsageError(
                f'--resume: {path} was evaluated with {what} (resume with the same arguments, '
                'or evaluate into a new directory)'
            )
    planned = {j[0] for j in settings['jobs']}
    kept = [r for r in kept if r.get('index') in planned]
    return kept, float(doc.get('wall_seconds', 0.0)), bool(doc.get('complete'))


def checkpoint_card(checkpoint: str | Path, required: bool = False):
    """Return a checkpoint's model card (None without one, unless `required`); UsageError."""
    from gnfactor_policy.card import CARD_NAME, read_checkpoint_card

    ckpt = Path(checkpoint).expanduser()
    try:
        card, _ = read_checkpoint_card(ckpt)
    except (OSError, ValueError) as exc:  # CardError is a ValueError
        raise UsageError(f'--checkpoint {ckpt}: {exc}') from None
    if card is None and required:
        raise UsageError(
            f'--checkpoint {ckpt} has no {CARD_NAME} to record into (train writes one; '
            f'docs/model.md, "Model cards")'
        )
    return card


def main(argv: list[str] | None = None) -> int:
    """Evaluate; 0 when every episode ran, 1 on a worker error, 2 on bad arguments."""
    args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        tasks, out = validate(args)
        if args.agent == 'policy':
            try:
                checkpoint_grid(args.checkpoint)  # readable before any worker starts
            except GraphError as exc:
                raise UsageError(str(exc)) from None
            card = checkpoint_card(args.checkpoint)
            untrained = [t for t in tasks if card is not None and t not in card.task_names()]
            if untrained:  # e.g. a generalisation task: evaluated, but said
                print(
                    f'evaluate: warning: the checkpoint was not trained on {untrained} (its card '
                    f'lists {card.task_names()})',
                    file=sys.stderr,
                )
        jobs = evaluation_plan(tasks, args.episodes, args.seeds, args.seed, args.per_task)
        domain = default_domain(args)
        domain_ids(domain, min(args.workers, len(jobs)))
    except UsageError as exc:
        print(f'evaluate: error: {exc}', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    config = EvaluateConfig(
        out=str(out),
        agent=args.agent,
        gif=args.gif,
        checkpoint=str(Path(args.checkpoint).expanduser().absolute()) if args.checkpoint else '',
        camera_rate=args.camera_rate,
        max_speed=args.sim_speed,
        keyframe_timeout=args.keyframe_timeout,
        episode_timeout=args.episode_timeout,
        keyframe_budgets=args.keyframe_budgets,
        precision=args.precision,
        verbose=args.verbose,
    )
    settings = run_settings(config, jobs)
    results: list[dict] = []
    wall_before = 0.0  # s, the interrupted runs' before a resume
    if args.resume:
        try:
            results, wall_before, was_complete = check_resumable(out / 'results.json', settings)
        except UsageError as exc:
            print(f'evaluate: error: {exc}', file=sys.stderr)
            return 2
        if was_complete:  # nothing to run, and its card entry (if any) is already there
            print(f'evaluate: {out / "results.json"} is complete: nothing to resume')
            return 0
        done = {r['index'] for r in results}
        print(
            f'evaluate: resuming {out}: {len(done)} kept, {len(jobs) - len(done)} to run',
            file=sys.stderr,
        )
        todo = [j for j in jobs if j.index not in done]
    else:
        todo = list(jobs)
    t0 = time.monotonic()

    def write(errors: list[str], complete: bool) -> dict:
        results.sort(key=lambda r: r['index'])
        doc = {
            'agent': args.agent,
            'checkpoint': config.checkpoint,
            'seeds': args.seeds,
            'episodes_per_variation_and_seed': None if args.per_task else args.episodes,
            'episodes_per_task_and_seed': args.episodes if args.per_task else None,
            'first_seed': args.seed,
            'seed_stride': SEED_STRIDE,
            # The layout ranges the seeds fall in (gnfactor_bringup.layout_splits), checked
            # when --split was given.
            'split': args.split,
            'layout_splits': splits_of(j.seed for j in jobs),
            'keyframe_budget': settings['keyframe_budget'],
            'complete': complete,
            'errors': errors,
            'wall_seconds': round(wall_before + time.monotonic() - t0, 1),
            'summary': summarise(results, args.seeds),
            'settings': settings,
            'episodes': results,
        }
        write_json_atomic(out / 'results.json', doc)
        return doc

    def on_result(row: dict) -> None:  # kept at once: a killed run loses only running episodes
        results.append(row)
        write([], False)

    write([], False)
    errors = (
        run_pool(
            _evaluate_worker,
            config,
            todo,
            args.workers,
            domain,
            on_result,
            f'evaluate {args.agent}',
        )
        if todo
        else []
    )
    complete = not errors and len(results) == len(jobs)
    doc = write(errors, complete)
    summary = doc['summary']
    md = markdown(summary, args.agent, args.seeds, args.episodes, args.per_task)
    if not complete:
        md = f'**INCOMPLETE** ({len(results)} of {len(jobs)} episodes): {errors}\n\n' + md
    if args.table8:
        md += '\n## Successes per seed (Table 8 form)\n\n' + table8(results, args.seeds)
    failed = failures(results)
    tmp = out / '.results.md.tmp'
    # The failures go to the file only: a long evaluation fails hundreds of episodes.
    tmp.write_text(md + (f'\n## Failed episodes\n\n{failed}' if failed else ''))
    os.replace(tmp, out / 'results.md')
    if complete:
        import shutil

        shutil.rmtree(out / '.work', ignore_errors=True)
    print(md)
    for e in errors:
        print(f'evaluate: error: {e}', file=sys.stderr)
    if args.record_card:
        if complete:
            record_card(config.checkpoint, doc, out / 'results.json', args.split)
        else:
            print('evaluate: incomplete run: nothing recorded in the model card', file=sys.stderr)
    return 0 if complete else 1


def record_card(checkpoint: str, doc: dict, results_path: Path, split: str) -> None:
    """Append the run's success table to the checkpoint's card.json and README.md."""
    from gnfactor_policy.card import add_evaluation, evaluation_from_results

    add_evaluation(checkpoint, evaluation_from_results(doc, str(results_path.absolute()), split))
    print(f'evaluate: recorded in the model card {Path(checkpoint) / "card.json"} ({split})')


if __name__ == '__main__':
    sys.exit(main())
