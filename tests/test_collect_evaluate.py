"""System tests of `collect` and `evaluate` (gnfactor_bringup).

Real graphs, sim faster than real time.

`collect` records two short slide_block episodes with NeRF ring views; the bags are read back
with gnfactor_policy.episode_dataset into training samples. `evaluate --agent expert` reports
mean +- std over two seeds. Bad arguments exit 2 and write nothing.

Run: . scripts/env.sh && ROS_DOMAIN_ID=47 python -m pytest tests/test_collect_evaluate.py -q
"""

from __future__ import annotations

import json
import os
import subprocess
import time

import numpy as np
import pytest

from gnfactor_bringup.process_graph import executable_path
from gnfactor_episodes import episode_bag as eb

DOMAIN = os.environ.get('ROS_DOMAIN_ID', '47')


def run(command: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    exe = executable_path('gnfactor_bringup', command)
    return subprocess.run(
        [str(exe), *args, '--domain-id', DOMAIN],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, 'OMP_NUM_THREADS': '1'},
    )


@pytest.mark.parametrize(
    'args, message',
    [
        (['--task', 'fly'], "unknown task 'fly'"),
        (
            ['--task', 'turn_tap', '--variations', '0', '7'],
            "task 'turn_tap': variation 7 is not in 0..1",
        ),
        (['--task', 'turn_tap', '--episodes', '0'], '--episodes must be >= 1'),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(tmp_path, args, message):
    out = tmp_path / 'out'
    full = args + (['--episodes', '1'] if '--episodes' not in args else [])
    for command in ('collect', 'evaluate'):
        r = run(command, *full, '--out', str(out), timeout=60)
        assert r.returncode == 2, r.stderr
        assert message in r.stderr and f'{command}: error:' in r.stderr
        assert not out.exists()


def test_bad_output_paths_and_checkpoint_exit_2(tmp_path):
    full = tmp_path / 'full'
    full.mkdir()
    (full / 'old.txt').write_text('x')
    r = run('collect', '--task', 'turn_tap', '--episodes', '1', '--out', str(full))
    assert r.returncode == 2 and 'is not empty' in r.stderr
    assert sorted(p.name for p in full.iterdir()) == ['old.txt']
    locked = tmp_path / 'locked'
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not os.access(locked, os.W_OK):  # root writes anywhere: nothing to test then
            r = run(
                'collect', '--task', 'turn_tap', '--episodes', '1', '--out', str(locked / 'new')
            )
            assert r.returncode == 2 and 'cannot create it' in r.stderr
    finally:
        locked.chmod(0o700)
    r = run(
        'evaluate',
        '--task',
        'turn_tap',
        '--episodes',
        '1',
        '--agent',
        'policy',
        '--checkpoint',
        str(tmp_path / 'nope'),
        '--out',
        str(tmp_path / 'e'),
    )
    assert r.returncode == 2 and 'not a checkpoint directory' in r.stderr
    assert not (tmp_path / 'e').exists()
    r = run(
        'evaluate',
        '--task',
        'turn_tap',
        '--episodes',
        '1',
        '--agent',
        'policy',
        '--out',
        str(tmp_path / 'e'),
    )
    assert r.returncode == 2 and 'needs --checkpoint' in r.stderr


def test_collect_two_episodes_and_read_them_back_as_samples(tmp_path):
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.data import SampleCache
    from gnfactor_policy.episode_dataset import bag_paths, load_episode, prepare_training_data
    from gnfactor_policy.train import perception_voxelizer

    out = tmp_path / 'demos'
    r = run(
        'collect',
        '--task',
        'slide_block',
        '--variations',
        '1',
        '2',
        '--episodes',
        '2',
        '--nerf-views',
        '3',
        '--seed',
        '5',
        '--out',
        str(out),
        timeout=180,
    )
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary['episodes'] == 2 and summary['complete']
    index = json.loads((out / 'index.json').read_text())
    assert index['complete'] and index['failed'] == []
    assert [(e['variation'], e['seed']) for e in index['episodes']] == [(1, 5), (2, 6)]
    assert not (out / '.incoming').exists()
    for e in index['episodes']:
        bag = out / e['path']
        meta = eb.read_episode_metadata(bag)
        assert meta['success'] is True and meta['complete'] is True
        assert (meta['task'], meta['variation'], meta['seed']) == (
            'slide_block',
            e['variation'],
            e['seed'],
        )
        assert meta['camera_calibration']['intrinsics']['width'] == 128
        # Receive times are sim time: ordered, starting at the recorder's start (a message
        # received before it is left out even when its callback runs late), spanning about the
        # episode's sim seconds (the sim ran faster than the wall clock).
        msgs = list(eb.read_episode(bag))
        times = [m.t_ns for m in msgs]
        back = [
            (msgs[i - 1].topic, times[i - 1], msgs[i].topic, times[i])
            for i in range(1, len(times))
            if times[i] < times[i - 1]
        ]
        assert not back, f'{len(back)} messages out of time order, first {back[0]}'
        assert times[0] >= meta['start_time_ns']
        span = (times[-1] - times[0]) * 1e-9
        # The bag spans most of the episode's sim time and never more. (Loosely: under load the
        # recorder's start/stop answers lag the worker's sim clock reads, and the worker waits for
        # the recorder's last ring views while the sim runs on.)
        assert 3.0 < span and 0.5 * e['sim_seconds'] < span < e['sim_seconds'] + 2.0, (
            span,
            e['sim_seconds'],
        )
        # Paced at real time (--sim-speed 1), never stalled: a fresh-clone CI run beside a
        # 2-worker collection measured 0.58 (2026-12-22); a sim that waits on its
        # subscribers or never steps falls far below that.
        assert e['sim_seconds'] > e['wall_seconds'] * 0.4
        n_kf = e['keyframes']
        # A keyframe set of 3 views per keyframe, and observation sets (--nerf-every 10).
        assert n_kf == 6 and eb.keyframe_view_count(bag) == 3 * n_kf
        assert e['messages']['/sim/nerf_views/color'] >= 3 * n_kf + 3
        assert e['messages']['/camera/camera/color/image_raw'] >= 8 * span  # ~10 Hz
        ep = load_episode(bag)
        marked = [f for f in ep.frames if f.keyframe_mark]
        assert len(marked) == n_kf and ep.frames[-1].keyframe_mark
        assert all(len(f.target_views) == 4 for f in marked)
        # Observation sets: on their own camera frames (the same header stamp), every 10th.
        own = [i for i, f in enumerate(ep.frames) if f.target_views and not f.keyframe_mark]
        assert len(own) >= 2 and all(len(ep.frames[i].target_views) == 4 for i in own)
        assert all(b - a >= 9 for a, b in zip(own, own[1:])), own
        assert ep.instruction == meta['instruction']
    assert len(bag_paths(out)) == 2

    cfg = GNFactorConfig.from_yaml('tiny')
    cache = prepare_training_data(out, tmp_path / 'run', cfg, workers=2)
    samples = SampleCache(cache, cfg, perception_voxelizer(cfg))
    n = cfg.model.grid_size
    assert len(samples) >= 12
    assert samples.instructions() == [
        'slide the block to blue target',
        'slide the block to rose target',
    ]
    input_only = 0
    for i in range(len(samples)):
        s = samples[i]
        assert s.voxels.shape == (10, n, n, n) and s.voxels[9].sum() > 20
        assert np.all((s.target.trans_index >= 0) & (s.target.trans_index < n))
        w, h = cfg.data.target_size  # the 128x128 views downscaled to the config's size
        # Input view + 3 ring views, of the observation's own moment: the chains start at the
        # observation sets, and the keyframes along them have theirs. Frame 0 starts one too
        # (keyframe 0's observation; the sim's first set came before the bag): its input view.
        assert s.target_rgb.shape in ((4, h, w, 3), (1, h, w, 3))
        input_only += len(s.target_rgb) == 1
        assert s.instruction in samples.instructions()
    assert input_only <= 2  # at most frame 0 of each of the two episodes

    # Interrupted: episode 1's bag was moved into place but its entry never reached index.json
    # (a kill between the two), and a worker's .incoming is left over.
    args = ['collect', '--task', 'slide_block', '--variations', '1', '2', '--episodes', '2',
            '--nerf-views', '3', '--seed', '5', '--out', str(out)]  # fmt: skip
    first = out / index['episodes'][0]['path']
    first_mtime = (first / 'metadata.yaml').stat().st_mtime_ns
    index['episodes'], index['complete'] = index['episodes'][:1], False
    (out / 'index.json').write_text(json.dumps(index))
    (out / '.incoming' / 'worker_0').mkdir(parents=True)
    (out / '.incoming' / 'worker_0' / 'sim.log').write_text('the killed run')
    r = run(*args[:-4], '--seed', '6', '--out', str(out), '--resume')
    assert r.returncode == 2 and 'collected with --seed 5, this run asks for 6' in r.stderr
    r = run(*args, '--resume', timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert 'removing episode_000001' in r.stderr and '1 kept, 0 discarded, 1 to run' in r.stderr
    resumed = json.loads((out / 'index.json').read_text())
    assert resumed['complete'] and resumed['failed'] == []
    assert [(e['variation'], e['seed']) for e in resumed['episodes']] == [(1, 5), (2, 6)]
    assert (first / 'metadata.yaml').stat().st_mtime_ns == first_mtime  # kept as it was
    assert eb.read_episode_metadata(out / resumed['episodes'][1]['path'])['seed'] == 6
    assert not (out / '.incoming').exists() and not (out / '.interrupted').exists()
    assert len(bag_paths(out)) == 2


def test_collect_with_a_distractor_pool_and_counterpart_records_what_the_sim_built(tmp_path):
    out = tmp_path / 'pooled'
    pool = ['gray', 'azure', 'orange']
    r = run('collect', '--task', 'turn_tap', '--episodes', '1', '--distractor-pool', 'gray',
            '--out', str(out), timeout=60)  # fmt: skip
    assert r.returncode == 2 and "task 'turn_tap' has no distractor pool" in r.stderr, r.stderr
    assert not out.exists()
    r = run('collect', '--task', 'push_buttons', '--episodes', '1', '--distractor-pool', 'mauve',
            '--out', str(out), timeout=60)  # fmt: skip
    assert r.returncode == 2 and "['mauve'] not in the palette" in r.stderr, r.stderr
    # Variation 1 is "push the lime button": every layout shows one of the pool's colours.
    r = run('collect', '--task', 'push_buttons', '--variations', '1', '--episodes', '1',
            '--distractor-pool', *pool, '--out', str(out), timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    index = json.loads((out / 'index.json').read_text())
    assert index['complete'] and index['distractor_pool'] == pool
    meta = eb.read_episode_metadata(out / index['episodes'][0]['path'])
    assert meta['distractor_pool'] == pool and meta['instruction'] == 'push the lime button'
    r = run('collect', '--task', 'push_buttons', '--variations', '1', '--episodes', '1',
            '--distractor-pool', 'gray', '--out', str(out), '--resume', timeout=60)  # fmt: skip
    assert r.returncode == 2 and 'collected with --distractor-pool' in r.stderr, r.stderr
    # The counterpart of that layout: the same scene, the instruction naming its pool distractor.
    twin = tmp_path / 'counterpart'
    r = run('collect', '--task', 'push_buttons', '--variations', '1', '--episodes', '1',
            '--counterpart', '--out', str(twin), timeout=60)  # fmt: skip
    assert r.returncode == 2 and '--counterpart: counterpart episodes need a' in r.stderr, r.stderr
    r = run('collect', '--task', 'push_buttons', '--variations', '1', '--episodes', '1',
            '--distractor-pool', *pool, '--counterpart', '--out', str(twin),
            timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    twin_index = json.loads((twin / 'index.json').read_text())
    assert twin_index['complete'] and twin_index['counterpart'] is True
    entry = twin_index['episodes'][0]
    twin_meta = eb.read_episode_metadata(twin / entry['path'])
    named = twin_meta['instruction'].removeprefix('push the ').removesuffix(' button')
    assert named in pool and twin_meta['counterpart'] and twin_meta['distractor_pool'] == pool
    assert (entry['variation'], entry['seed']) == (1, 0)  # the layout's
    assert entry['instruction_variation'] == twin_meta['instruction_variation'] != 1
    assert twin_meta['success'] is True
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    def first_image(bag) -> np.ndarray:
        msg = next(eb.read_episode(bag, ['/camera/camera/color/image_raw']))
        image = deserialize_message(msg.raw, Image)
        return np.frombuffer(bytes(image.data), np.uint8).reshape(image.height, image.width, -1)

    own_image = first_image(out / index['episodes'][0]['path'])
    changed = np.abs(first_image(twin / entry['path']).astype(int) - own_image).max(-1) > 30
    assert np.count_nonzero(changed) <= 3, np.count_nonzero(changed)  # the very same scene


def test_evaluate_expert_reports_mean_and_std_over_seeds(tmp_path):
    out = tmp_path / 'eval'
    r = run(
        'evaluate',
        '--task',
        'turn_tap',
        '--variations',
        '1',
        '--episodes',
        '1',
        '--seeds',
        '2',
        '--agent',
        'expert',
        '--gif',
        '--out',
        str(out),
        timeout=180,
    )
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    doc = json.loads((out / 'results.json').read_text())
    assert doc['complete'] and len(doc['episodes']) == 2
    assert sorted(e['seed'] for e in doc['episodes']) == [100000, 101000]
    v = doc['summary']['turn_tap']['variations']['1']
    assert v['per_seed'] == [100.0, 100.0] and v['mean'] == 100.0 and v['std'] == 0.0, json.dumps(
        doc['episodes'], indent=1
    )[:4000]  # the failed episode's end and statuses
    assert v['instruction'] == 'turn right tap'
    md = (out / 'results.md').read_text()
    assert '| turn_tap | 1 | turn right tap | 100.0 +- 0.0 | 100, 100 | 2 |' in md
    assert 'Failed episodes' not in md
    for e in doc['episodes']:  # the task as the expert left it: the right tap (index 1) turned
        angles = e['final_state']['angles']
        assert set(e['final_state']) == {'angles'} and len(angles) == 2, e
        assert abs(angles[1]) > abs(angles[0]), e
    for e in doc['episodes']:
        from PIL import Image

        with Image.open(out / e['gif']) as gif:
            assert gif.n_frames > 10 and gif.size == (128, 128)


def test_a_killed_evaluation_keeps_its_episodes_and_resumes(tmp_path):
    """SIGKILL (a session's end) after the first episode; --resume runs only the others."""
    out = tmp_path / 'eval'
    args = ['--task', 'turn_tap', '--variations', '1', '--episodes', '3', '--seeds', '1',
            '--agent', 'expert', '--out', str(out)]  # fmt: skip
    exe = executable_path('gnfactor_bringup', 'evaluate')
    proc = subprocess.Popen(
        [str(exe), *args, '--domain-id', DOMAIN],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, 'OMP_NUM_THREADS': '1'},
    )
    deadline, doc = time.monotonic() + 150.0, None
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / 'results.json').is_file():
                doc = json.loads((out / 'results.json').read_text())
                if doc['episodes']:
                    break
            time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    assert doc is not None and doc['episodes'], 'no episode finished in 150 s'
    time.sleep(2.0)  # the killed run's worker and graph end (PR_SET_PDEATHSIG)
    killed = json.loads((out / 'results.json').read_text())
    assert not killed['complete'] and 1 <= len(killed['episodes']) < 3
    r = run('evaluate', *args[:-2], '--seed', '100001', '--out', str(out), '--resume')
    assert r.returncode == 2 and 'another episode plan' in r.stderr, r.stderr
    r = run('evaluate', *args, '--resume', timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    n = len(killed['episodes'])
    assert f'{n} kept, {3 - n} to run' in r.stderr
    done = json.loads((out / 'results.json').read_text())
    assert done['complete'] and [e['seed'] for e in done['episodes']] == [100000, 100001, 100002]
    assert done['episodes'][:n] == killed['episodes']  # kept as they were, not run again
    assert done['summary']['turn_tap']['all']['episodes'] == 3
    assert done['wall_seconds'] >= killed['wall_seconds']
    r = run('evaluate', *args, '--resume')
    assert r.returncode == 0 and 'is complete: nothing to resume' in r.stdout


def test_evaluate_policy_runs_act_and_voxelizer_on_the_checkpoints_grid(tmp_path):
    """The policy path end to end with a tiny random checkpoint, on two tasks.

    act's keyframes are printed, and each task's episode stops at that task's own budget (8 for
    turn_tap, 16 for put_in_drawer: act's keyframe_budget is set between them), not at the
    largest; each episode is scored (a random policy is expected to fail).
    """
    from gnfactor_policy.checkpoint import save_checkpoint
    from gnfactor_policy.config import GNFactorConfig
    from gnfactor_policy.model import GNFactorModel

    cfg = GNFactorConfig.from_yaml('tiny')
    checkpoint = save_checkpoint(tmp_path / 'tiny', GNFactorModel(cfg), cfg)
    out = tmp_path / 'eval'
    r = run(
        'evaluate',
        '--task',
        'turn_tap',
        'put_in_drawer',
        '--variations',
        '0',
        '--episodes',
        '1',
        '--seeds',
        '1',
        '--agent',
        'policy',
        '--checkpoint',
        str(checkpoint),
        '--verbose',
        '--out',
        str(out),
        timeout=400,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'keyframe 0: TCP' in r.stdout and 'keyframe 1: TCP' in r.stdout
    assert 'episode finished (budget)' in r.stdout
    doc = json.loads((out / 'results.json').read_text())
    assert doc['complete'] and len(doc['episodes']) == 2
    assert doc['keyframe_budget'] == {'turn_tap': 8, 'put_in_drawer': 16}
    # --precision auto, resolved where it runs (fp32 on a CPU without native bf16) and passed to
    # act as that, so that results.json says which precision made its outcomes.
    from gnfactor_policy.policy_runner import resolve_precision

    precision = resolve_precision('cpu', 'auto')
    assert doc['settings']['precision'] == precision
    md = (out / 'results.md').read_text()
    failed = [e for e in doc['episodes'] if not e['success']]
    for e in failed:  # each failure listed with how the task was left
        assert f'| {e["task"]} | 0 | {e["seed"]} | {e["instruction"]} | {e["end"]} | ' in md, md
    assert ('## Failed episodes' in md) == bool(failed), md
    act_log = (out / '.logs' / 'worker_0' / 'act.log').read_text(errors='replace')
    assert f'on cpu ({precision}), grid' in act_log
    fields = {'turn_tap': {'angles'}, 'put_in_drawer': {'item_in'}}
    for episode, budget in zip(doc['episodes'], (8, 16)):
        assert episode['end'] in ('budget', 'success'), episode
        assert set(episode['final_state']) == fields[episode['task']], episode['final_state']
        if episode['end'] == 'budget':
            assert len(episode['outcomes']) == budget, (episode['task'], episode['outcomes'])


def test_a_second_run_on_a_domain_stops_before_starting_its_graph(tmp_path):
    # Two graphs on one domain run each other's episodes: each sim builds both runs' layouts and
    # each act answers both instructions, and neither run sees an error. (Seen when two
    # evaluations of the multi-task protocol started on domain 40 together.) The lock held here
    # stands in for the first run's.
    from gnfactor_bringup.sim_workers import lock_domain

    held = lock_domain(int(DOMAIN))
    try:
        out = tmp_path / 'e'
        r = run('evaluate', '--task', 'turn_tap', '--episodes', '1', '--agent', 'expert',
                '--out', str(out))  # fmt: skip
        assert r.returncode != 0, r.stdout
        assert f'ROS_DOMAIN_ID {DOMAIN} is in use by another evaluate or collect' in r.stderr
        assert f'(pid {os.getpid()},' in r.stderr, r.stderr
        assert not (out / '.logs' / 'worker_0' / 'sim.log').exists(), 'its graph was started'
    finally:
        held.close()
    # Released, the domain is free again: the same run goes through.
    r = run('evaluate', '--task', 'turn_tap', '--variations', '0', '--episodes', '1', '--seeds',
            '1', '--agent', 'expert', '--out', str(tmp_path / 'e2'))  # fmt: skip
    assert r.returncode == 0, r.stderr


def test_a_graph_already_on_the_domain_is_found_by_its_node_names(probe):
    # For graphs that collect and evaluate did not start (a launch file's): their node names.
    import rclpy

    from gnfactor_bringup.sim_workers import UsageError, refuse_a_busy_domain

    refuse_a_busy_domain(probe, int(DOMAIN), ['sim', 'act'], listen=0.5)  # none there: passes
    # Another participant, as another process's graph is: found through DDS discovery.
    context = rclpy.Context()
    rclpy.init(context=context)
    other_sim = rclpy.create_node('sim', context=context)
    try:
        t0 = time.monotonic()
        with pytest.raises(UsageError, match=f'ROS_DOMAIN_ID {DOMAIN} already runs node'):
            refuse_a_busy_domain(probe, int(DOMAIN), ['sim', 'act'], listen=20.0)
        assert time.monotonic() - t0 < 19.0  # it answers once discovery has the node
    finally:
        other_sim.destroy_node()
        rclpy.shutdown(context=context)
