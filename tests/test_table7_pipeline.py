"""table7_ablation.py's schedule: validation beside training, one evaluation at a time.

Also: trainings under SCHED_IDLE, and a failure or a signal stops it all.

The protocol's own code (`_train_pair_and_choose`, `_evaluate`) runs with stand-in `train` and
`evaluate` executables: small Python scripts that write checkpoints and results.json in the
real layout and log when and at which scheduling policy they ran. The real commands take hours;
what is tested here is the schedule around them.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Writes step_0000001..5 (a checkpoint every 0.3 s or FAKE_STEP_S[run], manifest last, as
# save_checkpoint does),
# then exits 0; FAKE_FAIL=<run name> exits 1 after step 1; SIGTERM exits 3 as train does.
FAKE_TRAIN = r"""
import json, os, signal, sys, time
from pathlib import Path
out = Path(sys.argv[sys.argv.index('--out') + 1])
log = Path(os.environ['FAKE_LOG'])
def note(**kw):
    with log.open('a') as f:
        f.write(json.dumps({'run': out.name, 't': time.time(), **kw}) + '\n')
def stop(*_):
    note(event='train_signal')
    sys.exit(3)
signal.signal(signal.SIGTERM, stop)
note(event='train_start', policy=os.sched_getscheduler(0),
     init=sys.argv[sys.argv.index('--init') + 1] if '--init' in sys.argv else None)
for step in range(1, 6):
    time.sleep(json.loads(os.environ.get('FAKE_STEP_S', '{}')).get(out.name, 0.3))
    ck = out / 'checkpoints' / f'step_{step:07d}'
    ck.mkdir(parents=True)
    (ck / 'manifest.json').write_text('{}')
    if os.environ.get('FAKE_FAIL') == out.name:
        print('loss is nan at step 1')
        sys.exit(1)
note(event='train_end')
"""

# Scores each checkpoint from FAKE_SCORES ({run: {step: %}}), taking 0.2 s or FAKE_EVALUATE_S.
FAKE_EVALUATE = r"""
import json, os, sys, time
from pathlib import Path
a = sys.argv
ck = Path(a[a.index('--checkpoint') + 1])
out = Path(a[a.index('--out') + 1])
split = a[a.index('--split') + 1]
task = a[a.index('--task') + 1]
log = Path(os.environ['FAKE_LOG'])
run = ck.parent.parent.name
t0 = time.time()
time.sleep(float(os.environ.get('FAKE_EVALUATE_S', '0.2')))
score = json.loads(os.environ['FAKE_SCORES'])[run][str(int(ck.name.split('_')[1]))]
out.mkdir(parents=True)
summary = {task: {'all': {'mean': score, 'std': 0.0}}}
(out / 'results.json').write_text(json.dumps({'complete': True, 'summary': summary}))
with log.open('a') as f:
    f.write(json.dumps({'run': run, 'event': 'evaluate', 'split': split, 'step': ck.name,
                        't0': t0, 't1': time.time(), 'policy': os.sched_getscheduler(0),
                        'workers': int(a[a.index('--workers') + 1]),
                        'domain': int(a[a.index('--domain-id') + 1]),
                        'precision': a[a.index('--precision') + 1] if '--precision' in a
                        else None}) + '\n')
"""

SCORES = {
    'peract_ablation': {'2': 40.0, '4': 30.0, '5': 35.0},
    'gnfactor_no_diffusion': {'2': 10.0, '4': 50.0, '5': 20.0},
}


@pytest.fixture
def protocol(tmp_path, monkeypatch, request):
    """Load the protocol with stand-in executables; returns (module, args, configs, root, log).

    The stand-in trainings run under SCHED_BATCH, except in tests marked `idle_trainings`: a
    SCHED_IDLE process gets no CPU while others want all of it (a test run beside a busy
    machine), and the timing these tests set up would then not happen.
    """
    spec = importlib.util.spec_from_file_location('table7', ROOT / 'scripts' / 'table7_ablation.py')
    t7 = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(t7)
    if request.node.get_closest_marker('idle_trainings') is None:
        monkeypatch.setattr(t7, '_TRAINING_POLICY', os.SCHED_BATCH)
    bins = {}
    for name, text in (('train', FAKE_TRAIN), ('evaluate', FAKE_EVALUATE)):
        path = tmp_path / 'bin' / name
        path.parent.mkdir(exist_ok=True)
        path.write_text(f'#!{sys.executable}\n{text}')
        path.chmod(0o755)
        bins[name] = path
    monkeypatch.setattr(t7, 'executable_path', lambda pkg, exe: bins[exe])
    monkeypatch.setattr(t7, '_POLL_S', 0.05)
    log = tmp_path / 'events.jsonl'
    monkeypatch.setenv('FAKE_LOG', str(log))
    monkeypatch.setenv('FAKE_SCORES', json.dumps(SCORES))
    args = SimpleNamespace(
        threads=1, cache_workers=1, iterations=None, validate_every=2, validation_episodes=1,
        test_episodes=1, seeds=1, workers=1, domain_id=70, precision='fp32', final_step=5,
        init_from=None,
    )  # fmt: skip
    configs = {name: tmp_path / f'{name}.yaml' for name in t7.MODELS}
    return t7, args, configs, tmp_path / 'multitask', log


def _events(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()]


def _finished(out: Path, score: float) -> None:
    """Write a finished open_drawer evaluation scoring `score` % in OUT, as FAKE_EVALUATE does."""
    out.mkdir(parents=True)
    summary = {'open_drawer': {'all': {'mean': score, 'std': 0.0}}}
    (out / 'results.json').write_text(json.dumps({'complete': True, 'summary': summary}))


@pytest.mark.idle_trainings
def test_checkpoints_are_validated_while_training_and_evaluations_never_overlap(
    protocol, monkeypatch
):
    t7, args, configs, root, log = protocol
    # 1 s per step: step 2's validation has 3 s to start before the training ends, also when a
    # loaded machine takes a second to start a process.
    monkeypatch.setenv('FAKE_STEP_S', json.dumps(dict.fromkeys(t7.MODELS, 1.0)))
    rows = t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    events = _events(log)
    # The best validation step of each model, and only it, is tested.
    assert rows['peract_ablation']['chosen'] == 'step_0000002'
    assert rows['gnfactor_no_diffusion']['chosen'] == 'step_0000004'
    assert rows['gnfactor_no_diffusion']['test_average'] == 50.0
    for name in t7.MODELS:
        ev = [e for e in events if e['run'] == name]
        end = next(e['t'] for e in ev if e['event'] == 'train_end')
        validated = {e['step']: e for e in ev if e.get('split') == 'validation'}
        # --validate-every 2 over steps 1..5: the even steps and the last.
        assert sorted(validated) == ['step_0000002', 'step_0000004', 'step_0000005']
        # Step 2 was validated while the model still trained; the last only once it was last.
        assert validated['step_0000002']['t0'] < end
        assert validated['step_0000005']['t0'] > end
        start = next(e for e in ev if e['event'] == 'train_start')
        assert start['policy'] == os.SCHED_IDLE
        assert all(e['policy'] == os.SCHED_OTHER for e in ev if e['event'] == 'evaluate')
        assert [e['step'] for e in ev if e.get('split') == 'test'] == [rows[name]['chosen']]
    spans = sorted((e['t0'], e['t1']) for e in events if e['event'] == 'evaluate')
    assert len(spans) == 8
    # --workers 1: one evaluation at a time, with one worker.
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:])), 'two evaluations at once'
    assert {e['workers'] for e in events if e['event'] == 'evaluate'} == {1}


def test_evaluations_beside_a_training_run_one_worker_and_alone_all(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # The PerAct ablation trains fast: all its evaluations run beside the other's training.
    # The field-on model's last validation and its test then run alone. (It trains for 10 s,
    # so the PerAct ablation's four evaluations are over by then also on a loaded machine.)
    steps = {'peract_ablation': 0.05, 'gnfactor_no_diffusion': 2.0}
    monkeypatch.setenv('FAKE_STEP_S', json.dumps(steps))
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    events = _events(log)
    evaluations = [e for e in events if e['event'] == 'evaluate']
    slow_end = next(e['t'] for e in events if e['event'] == 'train_end' and
                    e['run'] == 'gnfactor_no_diffusion')  # fmt: skip
    for e in evaluations:
        if e['t0'] < slow_end:  # the field-on model still training
            assert e['workers'] == 1, e
        if e['workers'] == 2:
            assert e['t0'] >= slow_end, e
    # (One that starts just after the training's end may still see it running and take one
    # worker: the protocol learns of the end when the process has exited. These two start
    # after it for sure: the last validation waits for the last checkpoint, the test for it.)
    alone = {(e['run'], e['step'], e['split']) for e in evaluations if e['workers'] == 2}
    assert alone >= {
        ('gnfactor_no_diffusion', 'step_0000005', 'validation'),
        ('gnfactor_no_diffusion', 'step_0000004', 'test'),
    }
    # Never more than --workers evaluation workers at once.
    assert max(len(_domains_at_once(evaluations, e)) for e in evaluations) <= 2


def test_while_both_models_are_not_done_no_evaluation_takes_every_worker(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # As a restart after both trainings and validations finished: the validations are reused
    # and both models reach their tests at once, with no evaluation running. The first must
    # not take both workers, or the other model waits for the whole of its test.
    for name in t7.MODELS:
        for step in (2, 4, 5):
            _finished(root / name / 'validation' / f'step_{step:07d}', SCORES[name][str(step)])
    monkeypatch.setenv('FAKE_STEP_S', json.dumps(dict.fromkeys(t7.MODELS, 0.0)))
    # 3 s per test: the two overlap also when a loaded machine takes a second to start one.
    monkeypatch.setenv('FAKE_EVALUATE_S', '3.0')
    # The field-on model reaches its test 0.75 s after the PerAct ablation (on the 2026-12-24
    # restart the two pipelines reached their tests at different moments too): both trainings
    # are over and no evaluation runs when the PerAct ablation's test asks for workers.
    choose_and_test = t7._choose_and_test
    late = {'peract_ablation': 0.25, 'gnfactor_no_diffusion': 1.0}

    def reach_test_late(args, tasks, run):
        time.sleep(late[run.name])
        return choose_and_test(args, tasks, run)

    monkeypatch.setattr(t7, '_choose_and_test', reach_test_late)
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    evaluations = [e for e in _events(log) if e['event'] == 'evaluate']
    done = {m: max(e['t1'] for e in evaluations if e['run'] == m) for m in t7.MODELS}
    for e in evaluations:
        (other,) = set(t7.MODELS) - {e['run']}
        if e['t0'] < done[other]:
            assert e['workers'] == 1, e
    assert {e['split'] for e in evaluations} == {'test'}  # the validations were reused
    tests = {e['run']: e for e in evaluations}
    a, b = (tests[m] for m in t7.MODELS)
    assert a['t0'] < b['t1'] and b['t0'] < a['t1'], 'the two tests did not run side by side'


def test_a_model_whose_test_is_finished_leaves_every_worker_to_the_other(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # A restart once the PerAct ablation's test is finished: its checkpoints, validations and
    # test are on disk. It must not train again, and the field-on model, training and testing,
    # is the only model not yet done: alone, its test takes both workers.
    done = root / 'peract_ablation'
    for step in range(1, 6):
        (done / 'checkpoints' / f'step_{step:07d}').mkdir(parents=True)
        (done / 'checkpoints' / f'step_{step:07d}' / 'manifest.json').write_text('{}')
    for step in (2, 4, 5):
        _finished(done / 'validation' / f'step_{step:07d}', SCORES['peract_ablation'][str(step)])
    _finished(done / 'test', 40.0)
    rows = t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    assert rows['peract_ablation']['chosen'] == 'step_0000002'
    assert rows['peract_ablation']['test_average'] == 40.0
    events = _events(log)
    assert not [e for e in events if e['run'] == 'peract_ablation'], 'the done model ran again'
    (test,) = [e for e in events if e['event'] == 'evaluate' and e['split'] == 'test']
    assert test['run'] == 'gnfactor_no_diffusion' and test['workers'] == 2, test


def test_a_model_trained_to_its_last_step_is_validated_and_tested_without_training(protocol):
    t7, args, configs, root, log = protocol
    # A restart on a machine that kept only the carried run: both trainings reached the final
    # step, the field-on model's validations are carried, its test is not. Nothing trains (no
    # demonstrations are collected for it), the PerAct ablation is validated and both tested.
    for name in t7.MODELS:
        for step in range(1, 6):
            ck = root / name / 'checkpoints' / f'step_{step:07d}'
            ck.mkdir(parents=True)
            (ck / 'manifest.json').write_text('{}')
    field = 'gnfactor_no_diffusion'
    for step in (2, 4, 5):
        _finished(root / field / 'validation' / f'step_{step:07d}', SCORES[field][str(step)])
    rows = t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    assert rows[field]['chosen'] == 'step_0000004'
    assert rows['peract_ablation']['chosen'] == 'step_0000002'
    events = _events(log)
    assert not [e for e in events if e['event'].startswith('train')], 'a trained model trained'
    tests = sorted((e['run'], e['step']) for e in events if e['split'] == 'test')
    assert tests == [(field, 'step_0000004'), ('peract_ablation', 'step_0000002')], tests
    validated = {e['run'] for e in events if e['split'] == 'validation'}
    assert validated == {'peract_ablation'}, 'carried validations ran again'


def test_demonstrations_are_collected_only_for_a_pair_not_yet_trained(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    out = root.parent
    collected = []
    monkeypatch.setattr(
        t7, '_collect', lambda a, o, t, argv, n: collected.append((t, n)) or o / t / 'demos'
    )
    tasks = {'open_drawer': [0, 1, 2], 'turn_tap': [0, 1]}
    ck = root / 'peract_ablation' / 'checkpoints' / 'step_0000005'
    ck.mkdir(parents=True)
    (ck / 'manifest.json').write_text('{}')
    # One model trained, the other not: both need the demonstrations.
    data = t7._demonstrations(args, out, root, tasks, lambda v: 4 * len(v))
    assert collected == [('open_drawer', 12), ('turn_tap', 8)]
    assert data == [out / 'open_drawer' / 'demos', out / 'turn_tap' / 'demos']
    ck = root / 'gnfactor_no_diffusion' / 'checkpoints' / 'step_0000005'
    ck.mkdir(parents=True)
    (ck / 'manifest.json').write_text('{}')
    collected.clear()
    assert t7._demonstrations(args, out, root, tasks, lambda v: 4 * len(v)) == data
    assert collected == [], 'a trained pair collected its demonstrations again'


def test_extra_collections_are_collected_after_the_tasks_and_trained_on_by_both(
    protocol, monkeypatch
):
    """--extra-collections: each one is collected by its own arguments into OUT/<name>/demos."""
    t7, args, configs, root, log = protocol
    out = root.parent
    spec = out / 'extra.yaml'
    spec.write_text(
        'push_buttons_pool4: [--task, push_buttons, --variations, 1, 3, --episodes, 4,\n'
        '  --distractor-pool, lime, gray]\n'
        'push_buttons_pool4_counterpart: [--task, push_buttons, --variations, 1, 3,\n'
        '  --episodes, 4, --distractor-pool, lime, gray, --counterpart]\n'
    )
    args.extra_collections = t7.read_extra_collections(spec, ['open_drawer'])
    commands = []
    monkeypatch.setattr(t7, 'executable_path', lambda pkg, exe: Path('/bin') / exe)
    monkeypatch.setattr(t7, '_run', lambda cmd, log_path: commands.append(cmd) or _index(cmd))
    data = t7._demonstrations(args, out, root, {'open_drawer': [0, 1]}, lambda v: 2 * len(v))
    names = ['open_drawer', 'push_buttons_pool4', 'push_buttons_pool4_counterpart']
    assert data == [out / n / 'demos' for n in names]
    assert [c[c.index('--out') + 1] for c in commands] == [str(d) for d in data]
    assert commands[2][1:13] == [
        '--task', 'push_buttons', '--variations', '1', '3', '--episodes', '4',
        '--distractor-pool', 'lime', 'gray', '--counterpart', '--workers',
    ]  # fmt: skip
    assert commands[0][1:7] == ['--task', 'open_drawer', '--variations', '0', '1', '--episodes']
    for cmd in commands:  # the field's ring views for every collection, as for the tasks
        assert cmd[cmd.index('--nerf-views') + 1] == '8' and '--nerf-every' in cmd
    for name in t7.MODELS:  # both trained: nothing collected, the same directories
        ck = root / name / 'checkpoints' / f'step_{args.final_step:07d}'
        ck.mkdir(parents=True)
        (ck / 'manifest.json').write_text('{}')
    commands.clear()
    assert t7._demonstrations(args, out, root, {'open_drawer': [0, 1]}, lambda v: 2) == data
    assert commands == []


def _index(cmd: list[str]) -> None:
    """Leave what collect leaves: a complete index.json with the episodes asked for."""
    out = Path(cmd[cmd.index('--out') + 1])
    out.mkdir(parents=True, exist_ok=True)
    n = int(cmd[cmd.index('--episodes') + 1])
    episodes = [{'path': f'e{i}', 'seed': i, 'variation': 0, 'keyframes': 3} for i in range(n)]
    (out / 'index.json').write_text(
        json.dumps({'complete': True, 'episodes': episodes, 'failed': []})
    )


@pytest.mark.parametrize(
    'text, match',
    [
        ('pool: [--task, push_buttons]\n', '--task and --episodes N are needed'),
        ('pool: [--task, push_buttons, --episodes, many]\n', 'a count >= 1'),
        ('pool: [--task, push_buttons, --episodes, 4, --workers, 2]\n', 'set by this script'),
        ('open_drawer: [--task, open_drawer, --episodes, 4]\n', 'other than the run'),
        ('pool: --task push_buttons\n', 'a list of collect arguments'),
        ('[--task, push_buttons]\n', 'a mapping'),
    ],
)
def test_a_bad_extra_collection_is_refused_with_its_name_and_reason(protocol, text, match):
    t7, args, configs, root, log = protocol
    spec = root.parent / 'extra.yaml'
    spec.write_text(text)
    with pytest.raises(ValueError, match=match):
        t7.read_extra_collections(spec, ['open_drawer'])


def test_only_a_checkpoint_at_the_last_step_counts_as_a_finished_training(protocol):
    t7, args, configs, root, log = protocol
    args.final_step = 6  # a run to 6 steps whose newest checkpoint is step 5 is not done
    ck = root / 'peract_ablation' / 'checkpoints' / 'step_0000005'
    ck.mkdir(parents=True)
    (ck / 'manifest.json').write_text('{}')
    assert not t7._trained(root / 'peract_ablation', args.final_step)
    args.final_step = 5
    assert t7._trained(root / 'peract_ablation', args.final_step)


def _domains_at_once(evaluations: list[dict], e: dict) -> list[int]:
    """Return the ROS domains of every evaluation running when `e` started (one per worker)."""
    beside = [o for o in evaluations if o['t0'] <= e['t0'] < o['t1']]
    return [d for o in beside for d in range(o['domain'], o['domain'] + o['workers'])]


def test_evaluations_side_by_side_run_on_ros_domains_of_their_own(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # Both models train at the same pace and each validation takes 1 s, so the two models'
    # validations of the same step run side by side. Two graphs on one domain run each other's
    # episodes (each sim builds both evaluations' layouts, each act answers both instructions).
    monkeypatch.setenv('FAKE_EVALUATE_S', '1.0')
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    evaluations = [e for e in _events(log) if e['event'] == 'evaluate']
    side_by_side = 0
    for e in evaluations:
        domains = _domains_at_once(evaluations, e)
        assert len(domains) == len(set(domains)), f'two graphs on one domain: {domains}'
        assert set(domains) <= {70, 71}, domains  # --domain-id 70, two worker slots
        side_by_side += len(domains) > 1
    assert side_by_side, 'no two evaluations ran side by side: nothing was checked'


@pytest.mark.parametrize('precision', ['fp32', 'bf16'])
def test_every_evaluation_of_a_run_uses_the_runs_precision(protocol, precision):
    # evaluate's default, 'auto', resolves per machine (bf16 on a CPU with oneDNN's bf16 path,
    # else fp32). A run spans machines: on 2026-12-23 the multi-task run's step-5000 validation,
    # begun in fp32, was resumed on an AVX-512 VM where 'auto' meant bf16, and evaluate refused
    # it. Validations and tests that a table compares must share one precision.
    t7, args, configs, root, log = protocol
    args.precision = precision
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    evaluations = [e for e in _events(log) if e['event'] == 'evaluate']
    assert {e['split'] for e in evaluations} == {'validation', 'test'}
    assert {e['precision'] for e in evaluations} == {precision}


def test_a_failed_training_stops_the_other_and_the_protocol(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    monkeypatch.setenv('FAKE_FAIL', 'peract_ablation')
    # The other model trains for 10 s, so it is still training when the failure comes even on a
    # machine loaded enough to start the failing one a second late.
    monkeypatch.setenv('FAKE_STEP_S', json.dumps({'gnfactor_no_diffusion': 2.0}))
    with pytest.raises(SystemExit, match=r'(?s)failed \(1\): .*train.*loss is nan at step 1'):
        t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    events = _events(log)
    other = [e['event'] for e in events if e['run'] == 'gnfactor_no_diffusion']
    assert 'train_signal' in other and 'train_end' not in other
    assert not t7._RUNNING


def test_a_signal_stops_trainings_and_evaluations_and_starts_nothing_after(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    # As SIGTERM to the script does (its handler), once both models have a validated step and
    # while both still train (1 s per step: 5 s of training), however slow the machine.
    monkeypatch.setenv('FAKE_STEP_S', json.dumps(dict.fromkeys(t7.MODELS, 1.0)))

    def stop_once_both_validated() -> None:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            done = {e['run'] for e in _events(log) if e.get('split') == 'validation'} if (
                log.exists()) else set()  # fmt: skip
            if done == set(t7.MODELS):
                break
            time.sleep(0.02)
        t7._stop_all()

    stopper = threading.Thread(target=stop_once_both_validated)
    stopper.start()
    with pytest.raises(SystemExit, match='stopped by a signal'):
        t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    stopper.join()
    events = _events(log)
    for name in t7.MODELS:
        ev = [e['event'] for e in events if e['run'] == name]
        assert 'train_signal' in ev and 'train_end' not in ev
    stop_t = max(e['t'] for e in events if e['event'] == 'train_signal')
    assert not [e for e in events if e['event'] == 'evaluate' and e['t0'] > stop_t]
    assert not [e for e in events if e.get('split') == 'test']
    assert not t7._RUNNING


def test_the_multitask_average_has_the_spread_of_its_per_seed_means(protocol):
    t7 = protocol[0]
    # Two tasks, three seed groups: the average's per-seed figures are the means over tasks,
    # its +- their population std (evaluate's per-task +-), its mean the mean of task means.
    summary = {
        'turn_tap': {'all': {'mean': 20.0, 'per_seed': [10.0, 20.0, 30.0]}},
        'open_drawer': {'all': {'mean': 10.0, 'per_seed': [10.0, 0.0, 20.0]}},
    }
    seeds = t7._seed_means_over_tasks(summary)
    assert seeds == [10.0, 10.0, 25.0]
    assert sum(seeds) / 3 == t7._mean_over_tasks(summary) == 15.0
    # A task without per-seed figures (or with fewer seed groups) gives no spread, not a wrong one.
    summary['open_drawer']['all']['per_seed'] = [10.0, 0.0]
    assert t7._seed_means_over_tasks(summary) is None
    assert t7._seed_means_over_tasks({'turn_tap': {'all': {'mean': 5.0}}}) is None


def test_init_from_starts_each_model_from_its_own_checkpoint(protocol, tmp_path):
    t7, args, configs, root, log = protocol
    for name in t7.MODELS:
        ck = tmp_path / 'stage1' / name / 'checkpoints' / 'step_0000010'
        ck.mkdir(parents=True)
        (ck / 'model.safetensors').write_bytes(b'')
    args.init_from = str(tmp_path / 'stage1' / '{model}' / 'checkpoints' / 'step_0000010')
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    starts = {e['run']: e['init'] for e in _events(log) if e['event'] == 'train_start'}
    assert starts == {
        name: str(tmp_path / 'stage1' / name / 'checkpoints' / 'step_0000010') for name in t7.MODELS
    }


def test_init_from_without_a_checkpoint_or_the_placeholder_stops_the_run(protocol, tmp_path):
    t7 = protocol[0]
    assert t7.init_checkpoint(None, 'peract_ablation') is None
    with pytest.raises(SystemExit, match='no checkpoint for peract_ablation'):
        t7.init_checkpoint(str(tmp_path / '{model}'), 'peract_ablation')
    with pytest.raises(SystemExit, match='must hold'):
        t7.init_checkpoint(str(tmp_path), 'peract_ablation')


def _trained_to_the_end(root: Path, name: str) -> None:
    """Write checkpoints step 1..5 of RUN `name` (its training done), as FAKE_TRAIN does."""
    for step in range(1, 6):
        ck = root / name / 'checkpoints' / f'step_{step:07d}'
        ck.mkdir(parents=True)
        (ck / 'manifest.json').write_text('{}')


def test_a_trained_models_first_validation_leaves_a_core_to_the_other_models_training(
    protocol, monkeypatch
):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # The 2026-12-25 restart: the PerAct ablation trained to its last step, the field-on model
    # not. The PerAct pipeline asked for workers before the field-on training had started, took
    # both, and the SCHED_IDLE training made 10 steps in 5 min beside its validation.
    _trained_to_the_end(root, 'peract_ablation')
    monkeypatch.setenv('FAKE_STEP_S', json.dumps({'gnfactor_no_diffusion': 0.5}))
    monkeypatch.setenv('FAKE_EVALUATE_S', '1.0')
    init_checkpoint = t7.init_checkpoint

    def slow_start(template, model):  # the field-on training starts 1 s after the pair
        time.sleep(1.0)
        return init_checkpoint(template, model)

    monkeypatch.setattr(t7, 'init_checkpoint', slow_start)
    t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    events = _events(log)
    training_end = next(e['t'] for e in events if e['event'] == 'train_end')
    peract = [e for e in events if e['event'] == 'evaluate' and e['run'] == 'peract_ablation']
    assert peract and peract[0]['t0'] < training_end  # it did run beside the training
    for e in peract:
        if e['t0'] < training_end:
            assert e['workers'] == 1, e


def test_a_restart_with_both_trainings_done_gives_neither_model_every_worker(protocol, monkeypatch):
    t7, args, configs, root, log = protocol
    args.workers = 2
    # Both trained to their last step, nothing validated: no training runs, so only the count
    # of models not yet done keeps the first evaluation from taking both workers while the
    # other model's evaluations wait.
    for name in t7.MODELS:
        _trained_to_the_end(root, name)
    monkeypatch.setenv('FAKE_EVALUATE_S', '1.0')
    rows = t7._train_pair_and_choose(args, configs, [], root, {'open_drawer': [0]})
    assert rows['gnfactor_no_diffusion']['chosen'] == 'step_0000004'
    evaluations = [e for e in _events(log) if e['event'] == 'evaluate']
    assert len(evaluations) == 8  # three validations and a test each
    done = {m: max(e['t1'] for e in evaluations if e['run'] == m) for m in t7.MODELS}
    for e in evaluations:
        (other,) = set(t7.MODELS) - {e['run']}
        if e['t0'] < done[other]:
            assert e['workers'] == 1, e
    assert max(len(_domains_at_once(evaluations, e)) for e in evaluations) <= 2
