"""Collect's episode plan, the replacement of failed expert episodes and the worker pool.

Fake workers in plain processes: no ROS graph.
"""

import multiprocessing as mp
import time

import pytest

from gnfactor_bringup.collect_command import (
    DemonstrationQuota,
    check_resumable,
    episode_plan,
    resume_jobs,
)
from gnfactor_bringup.sim_workers import EpisodeJob, UsageError, run_pool, worker_jobs
from gnfactor_episodes.collection_index import (
    CollectionIndex,
    IndexEntry,
    write_collection_index,
)


def test_failed_episodes_are_replaced_on_new_layouts_until_the_budget_runs_out():
    quota = DemonstrationQuota(requested=3, seed=10, max_replacements=2)
    plan = episode_plan('open_drawer', [0, 1, 2], 3, seed=10)
    assert [(j.index, j.variation, j.seed) for j in plan] == [(0, 0, 10), (1, 1, 11), (2, 2, 12)]
    assert quota.on_result(plan[0], True) == []
    first = quota.on_result(plan[1], False)
    # Same variation, the next unused index, its layout seed: never a planned episode's layout.
    assert [(j.index, j.task, j.variation, j.seed) for j in first] == [(3, 'open_drawer', 1, 13)]
    second = quota.on_result(first[0], False)
    assert [(j.index, j.variation, j.seed) for j in second] == [(4, 1, 14)]
    assert quota.on_result(second[0], False) == []  # the budget of 2 is spent
    assert quota.on_result(plan[2], True) == []
    assert (quota.kept, quota.replaced) == (2, 2)


def test_no_replacements_keeps_the_old_behaviour():
    quota = DemonstrationQuota(requested=2, seed=0, max_replacements=0)
    assert quota.on_result(EpisodeJob(0, 'turn_tap', 1, 0), False) == []
    assert quota.replaced == 0


def _fake_worker(k, domain_id, config, jobs_q, out_q):
    """Succeeds on odd layout seeds only; reports like serve_worker does."""
    for job in worker_jobs(jobs_q):
        out_q.put(
            {
                'type': 'result',
                'result': {
                    'index': job.index,
                    'task': job.task,
                    'variation': job.variation,
                    'seed': job.seed,
                    'success': job.seed % 2 == 1,
                    'worker': k,
                },
            }
        )
    out_q.put({'type': 'done', 'worker': k})


def test_pool_runs_the_replacements_that_results_ask_for():
    quota = DemonstrationQuota(requested=4, seed=0, max_replacements=4)
    results = []

    def on_result(r):
        results.append(r)
        return quota.on_result(
            EpisodeJob(r['index'], r['task'], r['variation'], r['seed']), r['success']
        )

    jobs = episode_plan('open_drawer', [0, 1], 4, seed=0)  # seeds 0..3: two fail
    errors = run_pool(_fake_worker, {}, jobs, 2, 150, on_result, 'test')
    assert errors == []
    # Even seeds fail: 0 and 2 are replaced by 4 and 5, 4 by 6, 6 by 7: 4 kept, 4 replaced.
    kept = sorted(r['seed'] for r in results if r['success'])
    assert kept == [1, 3, 5, 7]
    assert sorted(r['index'] for r in results) == list(range(8))
    assert quota.replaced == 4
    # A replacement keeps its failed episode's variation (the failures were all variation 0).
    variation = {r['index']: r['variation'] for r in results}
    assert [variation[i] for i in range(4, 8)] == [0, 0, 0, 0]
    assert variation[1] == variation[3] == 1


def _failing_worker(k, domain_id, config, jobs_q, out_q):
    """Worker 0 dies on its first job at once; the others report theirs only after that.

    The others wait for worker 0's error to be in the queue (config['dead']): under load a
    spawned worker 0 can start after worker 1 has already reported, and the replacement that
    earlier result asked for would then rightly run.
    """
    for job in worker_jobs(jobs_q):
        if k == 0:
            out_q.put({'type': 'error', 'worker': k, 'error': 'graph failed'})
            out_q.put({'type': 'done', 'worker': k})
            out_q.close()
            out_q.join_thread()  # the error is in the pipe before the others report
            config['dead'].set()
            return
        if not config['dead'].wait(timeout=60.0):
            raise RuntimeError('worker 0 never failed')
        time.sleep(0.2)
        out_q.put(
            {
                'type': 'result',
                'result': {
                    'index': job.index,
                    'task': job.task,
                    'variation': job.variation,
                    'seed': job.seed,
                    'success': False,
                },
            }
        )
    out_q.put({'type': 'done', 'worker': k})


def test_results_after_a_worker_error_are_still_recorded_but_add_no_jobs():
    results = []

    def on_result(r):
        results.append(r)
        return [EpisodeJob(100 + r['index'], r['task'], r['variation'], 100 + r['seed'])]

    jobs = episode_plan('open_drawer', [0], 4, seed=0)
    dead = mp.get_context('spawn').Event()
    errors = run_pool(_failing_worker, {'dead': dead}, jobs, 2, 150, on_result, 'test')
    assert errors == ['worker 0: graph failed']
    # Worker 0 took one job and died; worker 1 ran the other three, which reached on_result
    # after the error; the replacements they asked for were not run.
    assert len(results) == 3 and all(r['index'] < 4 for r in results)


class _FakeSession:
    """A SimSession whose waits for the ring views run out of time (the graph still works)."""

    def __init__(self):
        self.triggers: list[str] = []
        self.t = 0.0

    def sim_now(self) -> float:
        self.t += 0.1
        return self.t

    def sleep_sim(self, seconds: float, timeout: float = 30.0) -> None:
        self.t += seconds

    def call_trigger(self, service: str, timeout: float = 30.0):
        from types import SimpleNamespace

        self.triggers.append(service)
        return SimpleNamespace(success=True, message='')

    def wait(self, predicate, timeout: float, what: str) -> None:
        from gnfactor_bringup.sim_workers import WaitTimeout

        if not predicate():
            raise WaitTimeout(f'timed out after {timeout:g} s waiting for {what} (logs in x)')


class _FakeExpert:
    def prepare(self, task, variation, seed):
        return {'instruction': 'open the top drawer', 'episode_id': 'e1', 'keyframes': [{}] * 3}

    def run(self, task, variation, seed, keyframe_timeout, approach_noise):
        from gnfactor_bringup.expert_agent import ExpertEpisode

        return ExpertEpisode(
            task, variation, seed, 'e1', 'open the top drawer', ['SUCCEEDED'] * 3, success=True
        )


def test_ring_views_that_never_arrive_fail_the_episode_not_the_worker(tmp_path):
    from gnfactor_bringup.collect_command import CollectConfig, EpisodeCollector

    collector = EpisodeCollector.__new__(EpisodeCollector)  # no ROS graph: fakes around run()
    collector.session = _FakeSession()
    collector.config = CollectConfig(out=str(tmp_path), nerf_views=8, nerf_timeout=0.5)
    collector.agent = _FakeExpert()
    collector.meta_pub = type('Pub', (), {'publish': lambda self, msg: None})()
    collector.nerf_views = 8
    collector._nerf_images = collector._nerf_observation_images = 0
    collector._recorder_received = {}
    collector.successes = collector.failures = 0

    entry = collector.run(EpisodeJob(0, 'open_drawer', 0, 7))

    # A failed entry (collect replaces it on a new layout), the bag discarded, nothing raised.
    assert entry['success'] is False
    assert entry['reason'] == (
        'timed out after 0.5 s waiting for the NeRF views (logs in x): the recording is discarded'
    )
    assert collector.session.triggers == ['/recorder/start', '/recorder/discard']
    assert (collector.successes, collector.failures) == (0, 1)


def _interrupted(max_replacements: int) -> CollectionIndex:
    """Return a killed collection: 4 planned over variations 0, 1 (seed 10).

    Episode 0 kept, 1 failed (its replacement 4 queued, never finished), 2 kept, 3 never ran.
    """
    index = CollectionIndex(
        task='turn_tap', variations=[0, 1], requested=4, seed=10,
        max_replacements=max_replacements, replaced=1,
    )  # fmt: skip
    index.add(IndexEntry(0, 'turn_tap', 0, 10, path='episode_000000'))
    index.add(IndexEntry(1, 'turn_tap', 1, 11, success=False, reason='expert failed'))
    index.add(IndexEntry(2, 'turn_tap', 0, 12, path='episode_000002'))
    return index


def test_resume_runs_the_missing_planned_episodes_and_replaces_the_lost_replacement():
    jobs, replaced = resume_jobs(_interrupted(max_replacements=4))
    # Planned episode 3 on its own layout; variation 1's lost replacement on a fresh index (4
    # was handed out before the kill, so it counts as used), its seed 10 + 5.
    assert [(j.index, j.variation, j.seed) for j in jobs] == [(3, 1, 13), (5, 1, 15)]
    assert replaced == 2
    quota = DemonstrationQuota(4, 10, 4, kept=2, replaced=replaced)
    more = quota.on_result(jobs[1], False)  # and the next replacement goes on after it
    assert [(j.index, j.seed) for j in more] == [(6, 16)]


def test_resume_keeps_within_the_replacement_budget_and_a_finished_run_has_nothing_to_do():
    jobs, replaced = resume_jobs(_interrupted(max_replacements=1))
    assert [(j.index, j.variation) for j in jobs] == [(3, 1)] and replaced == 1
    done = CollectionIndex(task='turn_tap', variations=[0], requested=2, max_replacements=2)
    done.add(IndexEntry(0, 'turn_tap', 0, 0, path='a'))
    done.add(IndexEntry(1, 'turn_tap', 0, 1, path='b'))
    assert resume_jobs(done) == ([], 0)


def test_resume_refuses_other_settings_missing_bags_and_no_index(tmp_path):
    index = _interrupted(max_replacements=4)
    with pytest.raises(UsageError, match='does not exist'):
        check_resumable(tmp_path, index)
    write_collection_index(tmp_path, index)
    (tmp_path / 'episode_000000').mkdir()
    with pytest.raises(UsageError, match='1 kept bag.*missing.*episode_000002'):
        check_resumable(tmp_path, index)
    (tmp_path / 'episode_000002').mkdir()
    assert check_resumable(tmp_path, index).replaced == 1
    other = _interrupted(max_replacements=4)
    other.variations = [0, 1, 2]
    with pytest.raises(UsageError, match=r'--variations \[0, 1\], this run asks for \[0, 1, 2\]'):
        check_resumable(tmp_path, other)
    other = _interrupted(max_replacements=4)
    other.counterpart = True
    with pytest.raises(UsageError, match='--counterpart False, this run asks for True'):
        check_resumable(tmp_path, other)
