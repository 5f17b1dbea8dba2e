"""GNFactor's Table 7 ablation on this project's tasks (does the neural field help here).

Demonstrations on train layouts (`collect`, ring views at the keyframes and with every 10th
camera frame: the field's observation-time targets), then two models trained on the same cache,
steps and seeds, differing only in `field.enabled`:

- `gnfactor_no_diffusion`: the config as it is (field on; RGB reconstruction only, since no
  Stable Diffusion weights exist offline: teacher kind none);
- `peract_ablation`: the same with the field off (the PerAct-equivalent: voxel encoder,
  Perceiver, heads).

Single-task (default): a model pair per task, `--demos` demonstrations per variation. With
`--multitask` (the paper's form): one model pair on every task together, `--demos-per-task`
demonstrations per task (the paper's 20, the variations in turn), evaluated task by task with
`evaluate --episodes-per-task` (push_buttons' 50 variations in turn, not 25 of each); that
field-on model is the multi-task checkpoint. `--extra-collections FILE.yaml` adds more
collections (each a list of `collect` arguments, e.g. the main job's demonstrations) that both
models train on beside the tasks' own.

Every `train.checkpoint_every` steps checkpoint of each model is evaluated on validation layouts
(`evaluate --split validation`), the best step per model is chosen there (multi-task: by the
mean over tasks), and only that step is evaluated on test layouts (`evaluate --split test`,
3 seeds, at least --test-episodes per task and seed, recorded in its model card). The table
(task | PerAct ablation | GNFactor w/o diffusion, mean +- std over the test seeds) and every
figure go to OUT/table7.md and OUT/table7.json. Each stage resumes: a finished collect, training
or evaluation directory is used as it is, an interrupted collection or evaluation continues
(`collect --resume`, `evaluate --resume`: finished episodes are kept) and train continues
exactly from its newest checkpoint, so a run can span sessions.

The trainings run under SCHED_IDLE (the script sets it: run the script itself without `chrt`).
Each checkpoint is validated as soon as it is written, at the script's priority, beside the
trainings; a model whose training is done is tested while the other still trains. An
evaluation beside a training or another evaluation, or while the other model is not yet
done, runs one worker; one alone --workers. To stop the run without losing steps, send SIGTERM
(or Ctrl-C) to this script: it passes SIGTERM to its trainings, which save a checkpoint and
exit 3, and to a running evaluation, whose finished episodes the next run keeps.

On machines that keep nothing between sessions but the git checkout, `--carry DIR --carry-save`
copies what the stopped run needs (newest checkpoints whole, validation candidates,
evaluations with their finished episodes, collection indexes; tens of MB, not the GB of
demonstrations) into DIR to commit, and the next session's run with `--carry DIR` puts it back,
collects the demonstrations again from the same seeds (unless every model has reached its last
step: demonstrations feed training only) and goes on.

`--init-from DIR/{model}/checkpoints/step_N` trains each model on from another run's checkpoint
of the same model (`train --init`: its weights, a fresh optimizer and schedule; `{model}` is
each model's name), e.g. a second stage of a finished run with the same budget for both: its
steps count from 0 again, and the card's `init_from` names the start.

Run (the CPU recipe: sim50, 5000 steps; the two models train side by side on 2 cores):
  . scripts/env.sh && python scripts/table7_ablation.py --tasks push_buttons --out runs/table7
Multi-task: --multitask --tasks open_drawer turn_tap ... --iterations 10000 --validate-every 5000
Smoke run: --config tiny --demos 2 --iterations 2 --validation-episodes 1 --test-episodes 1
  --seeds 1
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Callable, Sequence

import yaml

from gnfactor_bringup.process_graph import executable_path
from gnfactor_bringup.sim_workers import default_domain
from gnfactor_policy.config import GNFactorConfig

MODELS = ('peract_ablation', 'gnfactor_no_diffusion')
# Commands started and not yet waited for (both models' pipelines run in threads).
_RUNNING: set[subprocess.Popen] = set()
# Set once the protocol stops: no command starts after it.
_STOPPING = threading.Event()
# Evaluation workers (one sim graph each) running, at most --workers in all; and the trainings
# running. An evaluation beside a training or another evaluation runs one worker: one graph
# and a 1-thread SCHED_IDLE training share 2 cores well, where two graphs starve the training
# and each other (docs/performance.md, "Evaluation speed by sim pacing": 8.6 s per episode with
# one worker, 13.8 core-s with two). Alone, an evaluation runs --workers.
_SLOTS = threading.Condition()
_busy_slots: set[int] = set()  # worker slots in use; slot k runs on ROS domain base + k
_TRAINING: set[subprocess.Popen] = set()
# Model pipelines (`_train_and_choose`) not yet done, counted when the pair starts. While two
# are, each evaluation runs one worker, also when the other model is between evaluations: the
# first test to start would otherwise take every worker and the other model's test would wait
# hours for it (a restart with both trainings done), and the two models would not see the same
# machine.
_PIPELINES = [0]
# The trainings' scheduling policy: SCHED_IDLE runs only on CPU nobody else wants.
_TRAINING_POLICY = os.SCHED_IDLE


def _take_workers(most: int) -> tuple[int, int]:
    """Wait for a free evaluation worker; return (workers, first slot) (see _SLOTS).

    The evaluation's workers run on ROS domains base + first .. base + first + workers - 1, so
    two evaluations side by side never share one (their graphs would run each other's episodes).
    """
    with _SLOTS:
        while len(_busy_slots) >= most:
            _SLOTS.wait()
        n = 1 if (_TRAINING or _busy_slots or _PIPELINES[0] > 1) else most
        first = next(k for k in range(most - n + 1) if _busy_slots.isdisjoint(range(k, k + n)))
        _busy_slots.update(range(first, first + n))
        return n, first


def _give_workers(workers: int, first: int) -> None:
    """Return an evaluation's workers (see _take_workers)."""
    with _SLOTS:
        _busy_slots.difference_update(range(first, first + workers))
        _SLOTS.notify_all()


# How often a model's pipeline looks for a new checkpoint to validate while it trains, s.
_POLL_S = 30.0


def _run(cmd: list[str], log: Path) -> None:
    """Run a command with its output in `log`; stop the protocol with its tail on failure."""
    _wait([_start(cmd, log)])


def _start(
    cmd: list[str], log: Path, idle: bool = False
) -> tuple[subprocess.Popen, list[str], Path]:
    """Start a command with its output appended to `log`; returns what `_wait` needs.

    `idle`: under SCHED_IDLE (Linux), so that evaluations beside it keep their pace.
    """
    if _STOPPING.is_set():  # a pipeline that was waiting for the evaluation lock
        sys.exit(f'stopped before: {" ".join(cmd)}')
    log.parent.mkdir(parents=True, exist_ok=True)
    print('+', ' '.join(cmd), flush=True)
    with log.open('a') as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
    if idle:
        # From here, not as preexec_fn (unsafe beside threads). Popen returns once the child
        # has exec'd, before torch starts its threads, and they inherit the policy.
        os.sched_setscheduler(proc.pid, _TRAINING_POLICY, os.sched_param(0))
    _RUNNING.add(proc)
    return proc, cmd, log


def _stop_all(*_signal) -> None:
    """SIGTERM every command still running and start no other (a training saves and exits 3).

    Also the handler of this script's SIGINT and SIGTERM: the pipelines then end as their
    commands do, and the next run of the same command goes on from there.
    """
    _STOPPING.set()
    for proc in list(_RUNNING):
        proc.terminate()


def _wait(started: list[tuple[subprocess.Popen, list[str], Path]]) -> None:
    """Wait for every started command; stop the protocol with a failed one's log tail."""
    codes = [(proc.wait(), cmd, log) for proc, cmd, log in started]
    for proc, _, _ in started:
        _RUNNING.discard(proc)
    for code, cmd, log in codes:
        if code != 0:
            sys.exit(f'failed ({code}): {" ".join(cmd)}\n{log.read_text()[-3000:]}')


def _per_variation(episodes: int, variations: list[int]) -> int:
    """Episodes per variation so that a task and seed get at least `episodes` in all."""
    return -(-episodes // len(variations))


def _episodes(results: Path) -> int:
    """Return how many episodes a results.json holds (-1 without one): the further evaluation."""
    if not results.is_file():
        return -1
    doc = json.loads(results.read_text())
    return len(doc.get('episodes', [])) + (1 if doc.get('complete') else 0)


def _results(out: Path) -> dict | None:
    """Return a finished evaluation's results.json, else None (also for an incomplete one)."""
    p = out / 'results.json'
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    return doc if doc.get('complete') else None


def _evaluate(args, tasks: dict[str, list[int]], checkpoint: Path, split: str, episodes: int,
              seeds: int, out: Path, record: bool) -> dict:  # fmt: skip
    """Evaluate (or reuse a finished `out`); returns results.json's per-task summary.

    One task: `episodes` at least per seed, split evenly over its variations (`--episodes`).
    Several (multi-task): `episodes` per task and seed, the variations in turn.
    """
    doc = _results(out)
    if doc is None:
        if (out / 'results.json').is_file() and 'settings' not in json.loads(
            (out / 'results.json').read_text()
        ):  # a failed run of an evaluate from before --resume: nothing it can go on from
            import shutil

            shutil.rmtree(out)
        if len(tasks) == 1:
            (variations,) = tasks.values()
            count = ['--variations', *map(str, variations),
                     '--episodes', str(_per_variation(episodes, variations))]  # fmt: skip
        else:
            count = ['--episodes-per-task', str(episodes)]
        cmd = [
            str(executable_path('gnfactor_bringup', 'evaluate')), '--task', *tasks, *count,
            '--seeds', str(seeds), '--agent', 'policy', '--checkpoint', str(checkpoint),
            '--split', split, '--out', str(out), '--precision', args.precision,
        ] + (['--record-card'] if record else []) + (
            # an interrupted one (this machine's or carried) goes on from its finished episodes
            ['--resume'] if (out / 'results.json').is_file() else [])  # fmt: skip
        workers, first = _take_workers(args.workers)
        domain = default_domain(args) + first
        try:
            _run(cmd + ['--workers', str(workers), '--domain-id', str(domain)],
                 out.parent / f'{out.name}.log')  # fmt: skip
        finally:
            _give_workers(workers, first)
        doc = _results(out)
    return doc['summary']


def _collect(args, out: Path, name: str, collect_args: list[str], episodes: int) -> Path:
    """Collect `episodes` demonstrations (`collect COLLECT_ARGS`) in OUT/<name>/demos; the dir.

    The ring views every model pair needs (`--nerf-views 8 --nerf-every 10`), the workers, the
    ROS domain and the directory are this script's. A complete collection is reused, an
    interrupted one resumed (`collect --resume`).
    """
    data = out / name / 'demos'
    index = data / 'index.json'
    if not index.is_file() or not json.loads(index.read_text()).get('complete'):
        _run([
            str(executable_path('gnfactor_bringup', 'collect')), *collect_args,
            '--workers', str(args.workers), '--domain-id', str(default_domain(args)),
            '--nerf-views', '8', '--nerf-every', '10', '--out', str(data),
        ] + (['--resume'] if index.is_file() else []), out / name / 'collect.log')  # fmt: skip
    doc = json.loads(index.read_text())
    if len(doc['episodes']) < episodes:
        # collect only warns (a user may accept fewer); the protocol compares models on the
        # demonstrations it asked for, so a short set stops it instead of training on it.
        sys.exit(
            f'{name}: {len(doc["episodes"])} of {episodes} demonstrations in {data} '
            f'({len(doc["failed"])} expert episodes failed, reasons in its index.json "failed"); '
            f'delete {data} and collect again on a machine without other load'
        )
    carried = out / name / 'carried_index.json'
    if carried.is_file():
        print(f'{name}: {_compare_collections(carried, index)}', flush=True)
    return data


# collect's arguments that this script sets for every collection (_collect).
_SCRIPT_COLLECT_ARGS = ('--workers', '--domain-id', '--nerf-views', '--nerf-every', '--out')


def read_extra_collections(path: Path, tasks: Sequence[str]) -> dict[str, tuple[list[str], int]]:
    """Read --extra-collections: {name: (collect's arguments, episodes)}, in the file's order.

    The file is YAML, a mapping from a collection's name (its folder in OUT) to the list of
    `collect` arguments that make it, e.g. `push_buttons_pool160: [--task, push_buttons,
    --variations, 1, 3, 4, 5, --episodes, 160, --distractor-pool, lime, gray, azure, orange]`.
    Both models train on these beside every task's demonstrations. ValueError names the entry
    and what is wrong with it.
    """
    doc = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: a mapping name: [collect arguments] expected')
    extras = {}
    for name, argv in doc.items():
        where = f'{path}: {name!r}'
        if not isinstance(argv, list) or not argv:
            raise ValueError(f'{where}: a list of collect arguments expected, got {argv!r}')
        argv = [str(a) for a in argv]
        if name in tasks or not re.fullmatch(r'[A-Za-z0-9_.-]+', str(name)):
            raise ValueError(f"{where}: a folder name other than the run's tasks expected")
        taken = sorted(set(argv) & set(_SCRIPT_COLLECT_ARGS))
        if taken:
            raise ValueError(f'{where}: {", ".join(taken)} are set by this script, not the file')
        if '--task' not in argv or '--episodes' not in argv[:-1]:
            raise ValueError(f'{where}: --task and --episodes N are needed')
        episodes = argv[argv.index('--episodes') + 1]
        if not episodes.isdigit() or int(episodes) < 1:
            raise ValueError(f'{where}: --episodes needs a count >= 1, got {episodes!r}')
        extras[str(name)] = (argv, int(episodes))
    return extras


def _demonstrations(
    args, out: Path, root: Path, tasks: dict[str, list[int]], episodes: Callable[[list[int]], int]
) -> list[Path]:
    """Collect (or reuse) each task's demonstrations for the model pair in ROOT; the directories.

    Demonstrations feed training only: when both models are trained to the last step (a run
    carried to a machine without its GBs of demonstrations) nothing is collected again.
    """
    extras = getattr(args, 'extra_collections', None) or {}
    if all(_trained(root / name, args.final_step) for name in MODELS):
        print(f'{root.name}: both models trained to step {args.final_step}: no collection',
              flush=True)  # fmt: skip
        return [out / name / 'demos' for name in [*tasks, *extras]]
    task_args = {
        t: (['--task', t, '--variations', *map(str, v), '--episodes', str(episodes(v))],
            episodes(v))
        for t, v in tasks.items()
    }  # fmt: skip
    return [_collect(args, out, name, a, n) for name, (a, n) in {**task_args, **extras}.items()]


def _compare_collections(carried: Path, index: Path) -> str:
    """Say whether a collection made again matches the carried run's (layout, keyframes, counts).

    The same seeds and scripted expert give the same episodes; the recorded message counts can
    still differ where the machine's timing does (a resumed training then goes on with data
    that is equivalent, not identical).
    """

    def key(doc: dict) -> dict:
        return {
            e['path']: (e['seed'], e['variation'], e['keyframes'], e.get('messages'))
            for e in doc['episodes']
        }

    a, b = key(json.loads(carried.read_text())), key(json.loads(index.read_text()))
    same_layouts = sum(1 for p in a if p in b and a[p][:3] == b[p][:3])
    same_counts = sum(1 for p in a if p in b and a[p] == b[p])
    return (
        f'collected again: {same_layouts} of {len(a)} carried episodes with the same layout and '
        f'keyframes, {same_counts} also with the same message counts'
    )


def _train_and_choose(
    args, config: Path, data: list[Path], run: Path, tasks: dict[str, list[int]]
) -> dict:
    """Train one model in RUN (resuming), validating its checkpoints as they come; its row.

    `train` runs under SCHED_IDLE and the evaluations at this script's priority, so an
    evaluation keeps its pace and training takes the CPU it leaves (each evaluation alone:
    `_evaluate`). A model whose training is done is validated and tested while the other
    still trains, so the second core is not idle while one model trains alone. A model whose
    test is finished (a restart) only reads its row: it neither trains nor counts as a model
    not yet done, so the other's evaluations take every worker from the start.
    """
    if _results(run / 'test') is not None:
        return _choose_and_test(args, tasks, run)  # its row only (not in _PIPELINES)
    try:
        return _train_validate_and_test(args, config, data, run, tasks)
    finally:
        with _SLOTS:  # the model is done: an evaluation of the other may take every worker
            _PIPELINES[0] -= 1
            _SLOTS.notify_all()


def _train_validate_and_test(
    args, config: Path, data: list[Path], run: Path, tasks: dict[str, list[int]]
) -> dict:
    """_train_and_choose for a model whose test is not finished (counted in _PIPELINES)."""
    if _trained(run, args.final_step):
        # the test follows the training's end; a finished training (a restart on a machine
        # that kept only the carried run) goes on with its validations and test
        return _choose_and_test(args, tasks, run)
    init = init_checkpoint(args.init_from, run.name)
    train = _start([
        str(executable_path('gnfactor_policy', 'train')), '--config', str(config),
        '--data', *map(str, data), '--out', str(run), '--threads', str(args.threads),
        '--cache-workers', str(args.cache_workers),
    ] + (['--iterations', str(args.iterations)] if args.iterations else [])
      + (['--init', str(init)] if init else []),
        run.parent / f'{run.name}.train.log', idle=True)  # fmt: skip
    with _SLOTS:
        _TRAINING.add(train[0])
    try:
        while train[0].poll() is None:
            for c in _candidates(_checkpoints(run), args.validate_every, final=False):
                _evaluate(args, tasks, c, 'validation', args.validation_episodes, 1,
                          run / 'validation' / c.name, False)  # fmt: skip
            _STOPPING.wait(_POLL_S)
    except BaseException:  # a failed or stopped evaluation: training saves and stops too
        train[0].terminate()
        train[0].wait()
        _RUNNING.discard(train[0])
        raise
    finally:
        with _SLOTS:
            _TRAINING.discard(train[0])
    _wait([train])
    return _choose_and_test(args, tasks, run)


def init_checkpoint(template: str | None, model: str) -> Path | None:
    """Return the checkpoint `--init-from TEMPLATE` names for MODEL (None without one).

    TEMPLATE holds `{model}`, replaced by the model's name; the directory must be a checkpoint
    (model.safetensors in it), else SystemExit says which model's is missing.
    """
    if not template:
        return None
    if '{model}' not in template:
        sys.exit(f'--init-from {template}: the path must hold {{model}} (each model its own)')
    path = Path(template.replace('{model}', model))
    if not (path / 'model.safetensors').is_file():
        sys.exit(f'--init-from: no checkpoint for {model} at {path} (no model.safetensors)')
    return path


def _train_pair_and_choose(
    args, configs: dict[str, Path], data: list[Path], root: Path, tasks: dict[str, list[int]]
) -> dict[str, dict]:
    """Train both models on the same demonstrations in ROOT/<model>; each model's row.

    They train at the same time, one torch thread each, so that both see the same machine (a
    VM's speed varies by up to 3x over an hour). The first failure stops everything this script
    started (a training saves a checkpoint first) and stops the protocol with its message.
    """
    # Every model whose test is not finished counts as not done before either pipeline starts:
    # counted only once its training started, a trained model's first validation (a restart)
    # took every worker before the other model's training was counted, and starved it.
    with _SLOTS:
        _PIPELINES[0] += sum(_results(root / name / 'test') is None for name in MODELS)
    with ThreadPoolExecutor(len(MODELS)) as pool:
        futures = {
            name: pool.submit(_train_and_choose, args, configs[name], data, root / name, tasks)
            for name in MODELS
        }
        done, _ = wait(futures.values(), return_when=FIRST_EXCEPTION)
        failed = [f for f in done if f.exception() is not None]
        if failed and not _STOPPING.is_set():
            _stop_all()
            raise failed[0].exception()
    if _STOPPING.is_set():
        sys.exit('stopped by a signal: the same command goes on from the newest checkpoints')
    return {name: f.result() for name, f in futures.items()}


# Files of a checkpoint that evaluation needs; training's resume also needs the optimizer.
_INFERENCE_FILES = ('model.safetensors', 'config.yaml', 'manifest.json', 'card.json', 'README.md')
_TRAINING_FILES = ('optimizer.safetensors', 'trainer.json')


def _step(checkpoint: Path) -> int:
    """Return the training step of a step_NNNNNNN checkpoint directory."""
    return int(checkpoint.name.split('_')[1])


def _checkpoints(run: Path) -> list[Path]:
    """Return a training run's complete checkpoints (manifest written), oldest first."""
    return sorted(
        p for p in (run / 'checkpoints').glob('step_*') if (p / 'manifest.json').is_file()
    )


def _trained(run: Path, final_step: int) -> bool:
    """Return whether RUN's training is done: a complete checkpoint at its final step."""
    return any(_step(c) >= final_step for c in _checkpoints(run))


def _candidates(checkpoints: list[Path], validate_every: int, final: bool = True) -> list[Path]:
    """Return the checkpoints `_choose_and_test` validates: every N-th step's and the newest.

    `final=False`, for a run that still trains: its newest checkpoint is not yet the last, so
    it counts only if it is an N-th step's.
    """
    if not validate_every or not checkpoints:
        return list(checkpoints)
    return [
        c for c in checkpoints
        if _step(c) % validate_every == 0 or (final and c == checkpoints[-1])
    ]  # fmt: skip


def _copy_files(src: Path, dst: Path, names: tuple[str, ...]) -> None:
    """Copy the named files of `src` that exist into `dst` (made), through a temporary folder."""
    import shutil

    tmp = dst.with_name(f'.{dst.name}.tmp')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name in names:
        if (src / name).is_file():
            shutil.copy2(src / name, tmp / name)
    if dst.exists():
        shutil.rmtree(dst)
    tmp.rename(dst)


def carry_save(out: Path, carry: Path, validate_every: int) -> list[str]:
    """Copy what a stopped run needs to go on on another machine from OUT into CARRY; the paths.

    For a run that spans sessions on machines that keep nothing but the git checkout. CARRY
    gets, relative to OUT: each training run's newest checkpoint whole (weights, optimizer and
    trainer state: `train` resumes from it exactly), its other validation candidates as
    inference copies (weights, config, manifest, card), every evaluation's results.json (an
    interrupted one goes on from its finished episodes), and each collection's index.json (to
    check that the demonstrations collected again match; the carried one where this machine
    did not collect). The demonstrations themselves (GBs) are collected again from the same
    seeds. CARRY is replaced as a whole.
    """
    import shutil

    if carry.exists():
        shutil.rmtree(carry)
    carry.mkdir(parents=True)
    saved = []
    for ck_dir in sorted(out.rglob('checkpoints')):
        steps = _checkpoints(ck_dir.parent)
        for c in _candidates(steps, validate_every):
            names = _INFERENCE_FILES + (_TRAINING_FILES if c == steps[-1] else ())
            _copy_files(c, carry / c.relative_to(out), names)
            saved.append(str(c.relative_to(out)))
    for results in sorted(out.rglob('results.json')):  # finished and interrupted ones
        _copy_files(results.parent, carry / results.parent.relative_to(out), ('results.json',))
        saved.append(str(results.relative_to(out)))
    for index in sorted(out.glob('*/demos/index.json')):
        _copy_files(index.parent, carry / index.parent.relative_to(out), ('index.json',))
        saved.append(str(index.relative_to(out)))
    for carried in sorted(out.glob('*/carried_index.json')):
        # a run that did not collect here (its models were trained) passes the index on
        index = carry / carried.parent.name / 'demos' / 'index.json'
        if not index.is_file():
            index.parent.mkdir(parents=True, exist_ok=True)
            index.write_bytes(carried.read_bytes())
            saved.append(str(index.relative_to(carry)))
    return saved


def carry_restore(carry: Path, out: Path) -> list[str]:
    """Put a carried run's checkpoints and evaluations into OUT; the paths restored.

    What OUT already holds is kept: a checkpoint of the same name there is this machine's own,
    and so is an evaluation there that got at least as far as the carried one. The carried
    collection indexes go to OUT/<task>/carried_index.json, beside the demonstrations to be
    collected again, for comparison.
    """
    restored = []
    for src in sorted(carry.rglob('checkpoints/step_*')):  # not validation/step_* (results)
        dst = out / src.relative_to(carry)
        if src.is_dir() and not (dst / 'manifest.json').is_file():
            _copy_files(src, dst, _INFERENCE_FILES + _TRAINING_FILES)
            restored.append(str(dst.relative_to(out)))
    for results in sorted(carry.rglob('results.json')):
        dst = out / results.parent.relative_to(carry)
        if _episodes(results) > _episodes(dst / 'results.json'):
            _copy_files(results.parent, dst, ('results.json',))
            restored.append(str(dst.relative_to(out) / 'results.json'))
    for index in sorted(carry.glob('*/demos/index.json')):
        task = index.parent.parent.name
        (out / task).mkdir(parents=True, exist_ok=True)
        (out / task / 'carried_index.json').write_bytes(index.read_bytes())
        restored.append(f'{task}/carried_index.json')
    return restored


def _mean_over_tasks(summary: dict) -> float:
    """Mean of the tasks' success rates (%): the multi-task figure (Table 7's 'average')."""
    return sum(t['all']['mean'] for t in summary.values()) / len(summary)


def _seed_means_over_tasks(summary: dict) -> list[float] | None:
    """Each seed group's mean over the tasks (%); None where a task has no per-seed figures.

    Their mean is `_mean_over_tasks` (every task ran every seed group); their spread is the
    average's +- in Table 7, as evaluate's per-task +- is the spread of per_seed.
    """
    per_task = [t['all'].get('per_seed') or [] for t in summary.values()]
    seeds = len(per_task[0]) if per_task else 0
    if not seeds or any(len(p) != seeds for p in per_task):
        return None
    return [sum(p[i] for p in per_task) / len(per_task) for i in range(seeds)]


def _choose_and_test(args, tasks: dict[str, list[int]], run: Path) -> dict:
    """Validate every checkpoint of `run`, test the best one; the model's row of the table."""
    # A long multi-task run has many; the newest always counts.
    steps = _candidates(_checkpoints(run), args.validate_every)
    if not steps:
        sys.exit(f'{run}: no checkpoints')
    validation = {
        c.name: _mean_over_tasks(
            _evaluate(
                args,
                tasks,
                c,
                'validation',
                args.validation_episodes,
                1,
                run / 'validation' / c.name,
                False,
            )  # fmt: skip
        )
        for c in steps
    }
    # The best validation step (the later one on a tie); only it sees the test layouts.
    best = max(steps, key=lambda c: (validation[c.name], c.name))
    test = _evaluate(args, tasks, best, 'test', args.test_episodes, args.seeds, run / 'test', True)
    seed_means = _seed_means_over_tasks(test)
    return {
        'validation': {k: round(v, 2) for k, v in validation.items()},
        'chosen': best.name,
        'test': {task: t['all'] for task, t in test.items()},
        'test_average': round(_mean_over_tasks(test), 2),
        'test_average_per_seed': seed_means and [round(m, 2) for m in seed_means],
        # population std over the seed groups, as evaluate reports each task's
        'test_average_std': seed_means and round(statistics.pstdev(seed_means), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--tasks', nargs='+', required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument(
        '--variations', type=int, nargs='+', help='of every task (default: all of each)'
    )
    ap.add_argument(
        '--multitask', action='store_true', help='one model pair on every task together'
    )
    ap.add_argument('--config', default='sim50', help='the field-on config (YAML or bundled)')
    ap.add_argument('--demos', type=int, default=20, help='demonstrations per variation')
    ap.add_argument(
        '--demos-per-task', type=int, default=20, help='--multitask: demonstrations per task'
    )
    ap.add_argument(
        '--extra-collections', metavar='FILE.yaml',
        help="--multitask: more collections both models train on beside every task's "
        "demonstrations, e.g. the main job's (a mapping name: [collect arguments]; "
        'read_extra_collections)',
    )  # fmt: skip
    ap.add_argument('--iterations', type=int, default=None, help="default: the config's")
    ap.add_argument(
        '--checkpoint-every', type=int, default=None,
        help="default: the config's; a run that spans sessions loses at most this many steps "
        'when its process is killed (SIGINT/SIGTERM save at once)',
    )  # fmt: skip
    ap.add_argument(
        '--validation-episodes', type=int, default=16,
        help='per task and checkpoint (at least; one task: split evenly over its variations)',
    )  # fmt: skip
    ap.add_argument(
        '--test-episodes', type=int, default=25,
        help="per task and seed (at least; Table 7's 25; one task: split evenly over its "
        'variations)',
    )  # fmt: skip
    ap.add_argument(
        '--validate-every', type=int, default=0,
        help='validate the checkpoints of every N-th step only (default: every checkpoint)',
    )  # fmt: skip
    ap.add_argument('--seeds', type=int, default=3, help='test seed groups (mean +- std)')
    ap.add_argument(
        '--workers', type=int, default=2,
        help="collect's workers, and evaluation workers in all (one per evaluation beside a "
        'training or another evaluation, all of them for one alone)',
    )  # fmt: skip
    ap.add_argument(
        '--domain-id', type=int, default=None,
        help='ROS_DOMAIN_ID of evaluation worker slot 0 (slot k: +k; collect: its workers from '
        'it; default: $ROS_DOMAIN_ID or 40)',
    )  # fmt: skip
    ap.add_argument(
        '--precision', choices=('fp32', 'bf16'), default='fp32',
        help="act's precision in every evaluation of the run (default fp32). Fixed, not "
        "evaluate's 'auto', which resolves per machine: a run spans machines, and its "
        'checkpoints and models are compared on one precision',
    )  # fmt: skip
    ap.add_argument(
        '--threads', type=int, default=1,
        help='torch threads per training (the two models train at the same time)',
    )  # fmt: skip
    ap.add_argument(
        '--cache-workers', type=int, default=1, help='processes building each sample cache'
    )
    ap.add_argument(
        '--init-from', metavar='DIR/{model}/...',
        help="train each model on from this checkpoint ('{model}': the model's name; "
        'train --init: fresh optimizer and schedule)',
    )  # fmt: skip
    ap.add_argument(
        '--carry', metavar='DIR',
        help='a run carried between machines (e.g. a folder in the git checkout): its '
        'checkpoints and evaluations are put into OUT before the run goes on',
    )  # fmt: skip
    ap.add_argument(
        '--carry-save', action='store_true',
        help='copy what the run in OUT needs to go on into --carry DIR, and exit. Stop the '
        'run first (SIGTERM to this script) to carry its newest state; beside a running run it '
        'carries the newest complete checkpoints (written atomically), an insurance copy',
    )  # fmt: skip
    args = ap.parse_args()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop_all)
    out = Path(args.out)
    if args.carry_save:
        if not args.carry:
            ap.error('--carry-save needs --carry DIR')
        saved = carry_save(out, Path(args.carry), args.validate_every)
        print(f'carried {len(saved)} item(s) from {out} to {args.carry}:', *saved, sep='\n  ')
        return
    out.mkdir(parents=True, exist_ok=True)
    if args.carry and Path(args.carry).is_dir():
        restored = carry_restore(Path(args.carry), out)
        print(f'restored {len(restored)} item(s) from {args.carry}:', *restored, sep='\n  ')
    for name in MODELS:  # a wrong start stops the run before anything is collected or trained
        init_checkpoint(args.init_from, name)
    base = GNFactorConfig.from_yaml(args.config)
    configs = {}
    for name in MODELS:
        d = base.to_dict()
        d['name'] = f'{base.name}_{name}'
        d['field']['enabled'] = name != 'peract_ablation'
        if args.checkpoint_every:
            d['train']['checkpoint_every'] = args.checkpoint_every
        configs[name] = out / f'{name}.yaml'
        GNFactorConfig.from_dict(d).to_yaml(configs[name])
    from xarm_sim_bridge.tasks import get_task

    tasks = {t: args.variations or list(range(get_task(t).variation_count())) for t in args.tasks}
    if args.extra_collections and not args.multitask:
        ap.error('--extra-collections needs --multitask (one model pair for every collection)')
    try:
        args.extra_collections = (
            read_extra_collections(Path(args.extra_collections), list(tasks))
            if args.extra_collections
            else {}
        )
    except (OSError, ValueError, yaml.YAMLError) as exc:
        ap.error(f'--extra-collections: {exc}')
    args.final_step = args.iterations or base.train.iterations
    table = {}
    if args.multitask:
        root = out / 'multitask'
        data = _demonstrations(args, out, root, tasks, lambda v: args.demos_per_task)
        rows = _train_pair_and_choose(args, configs, data, root, tasks)
        for task in tasks:
            table[task] = {name: {**rows[name], 'test': rows[name]['test'][task]}
                           for name in MODELS}  # fmt: skip
        table['average'] = {
            name: {'chosen': rows[name]['chosen'],
                   'test': {'mean': rows[name]['test_average'],
                            'std': rows[name]['test_average_std'],
                            'per_seed': rows[name]['test_average_per_seed']}}
            for name in MODELS
        }  # fmt: skip
    else:
        for task, variations in tasks.items():
            one = {task: variations}
            data = _demonstrations(args, out, out / task, one, lambda v: args.demos * len(v))
            rows = _train_pair_and_choose(args, configs, data, out / task, one)
            table[task] = {name: {**rows[name], 'test': rows[name]['test'][task]}
                           for name in MODELS}  # fmt: skip
    (out / 'table7.json').write_text(json.dumps(table, indent=1))
    form = (
        f'one model pair on all {len(tasks)} tasks' if args.multitask else 'one model pair per task'
    )
    lines = [
        f'Success on test layouts (%), mean +- std over {args.seeds} seed(s), at least '
        f'{args.test_episodes} episode(s) per task and seed; {form}; step chosen on validation '
        'layouts.',
        '',
        '| task | PerAct ablation (field off) | GNFactor w/o diffusion (field on) |',
        '|---|---|---|',
    ]
    for task, row in table.items():
        cells = []
        for m in MODELS:
            t = row[m]['test']
            std = '' if t['std'] is None else f' +- {t["std"]:.1f}'  # None: no per-seed figures
            cells.append(f'{t["mean"]:.1f}{std} ({row[m]["chosen"]})')
        lines.append(f'| {task} | {cells[0]} | {cells[1]} |')
    (out / 'table7.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
