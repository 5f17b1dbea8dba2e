"""The expert's approach-keyframe noise (pure; no ROS) and collect's check of its value."""

import argparse

import numpy as np
import pytest

from gnfactor_bringup.collect_command import validate
from gnfactor_bringup.expert_noise import approach_count, approach_rng, perturb_approach
from gnfactor_bringup.sim_workers import UsageError


def _kf(x, ignore, gripper_open=True):
    return {
        'position': [x, 0.0, 0.2],
        'quaternion': [0.0, 0.0, 0.0, 1.0],
        'gripper_open': gripper_open,
        'ignore_collisions': ignore,
        'label': f'k{x}',
    }


# open_drawer's shape: tilt, face (free space), grasp (contact), then free-space moves again.
PLAN = [
    _kf(0.40, True),
    _kf(0.41, True),
    _kf(0.56, False, False),
    _kf(0.45, True, False),
    _kf(0.45, True),
]


def test_only_the_leading_free_space_keyframes_move_within_the_bound():
    assert approach_count(PLAN) == 2
    assert approach_count([_kf(0.5, False), _kf(0.5, True)]) == 0
    out, shifts = perturb_approach(PLAN, 0.04, approach_rng(7))
    assert len(shifts) == 2
    for before, after, shift in zip(PLAN[:2], out[:2], shifts):
        moved = np.subtract(after['position'], before['position'])
        assert np.allclose(moved, shift, atol=1e-5)
        assert np.all(np.abs(moved) <= 0.04) and np.linalg.norm(moved) > 1e-4
        assert {k: v for k, v in after.items() if k != 'position'} == {
            k: v for k, v in before.items() if k != 'position'
        }
    assert out[2:] == PLAN[2:]  # the grasp and everything after it are exact
    assert PLAN[0]['position'] == [0.40, 0.0, 0.2]  # the input is not modified


def test_shifts_are_deterministic_per_seed_and_differ_between_seeds():
    a = perturb_approach(PLAN, 0.04, approach_rng(3))[1]
    assert a == perturb_approach(PLAN, 0.04, approach_rng(3))[1]
    assert a != perturb_approach(PLAN, 0.04, approach_rng(4))[1]
    # Over many seeds the shifts cover the box on every axis, not just one corner.
    many = np.array([perturb_approach(PLAN, 0.04, approach_rng(s))[1][0] for s in range(200)])
    assert np.all(many.min(axis=0) < -0.03) and np.all(many.max(axis=0) > 0.03)


def test_zero_noise_changes_nothing_and_bad_noise_is_refused():
    out, shifts = perturb_approach(PLAN, 0.0, approach_rng(0))
    assert out == PLAN and shifts == []
    for bad in (-0.01, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='approach noise'):
            perturb_approach(PLAN, bad, approach_rng(0))


@pytest.mark.parametrize('noise', [-0.01, 0.5, float('nan')])
def test_collect_refuses_a_bad_approach_noise(tmp_path, noise):
    args = argparse.Namespace(
        task='open_drawer',
        variations=None,
        episodes=2,
        workers=1,
        seed=0,
        max_replacements=None,
        nerf_views=0,
        camera_rate=10.0,
        approach_noise=noise,
        out=str(tmp_path / 'out'),
    )
    with pytest.raises(UsageError, match='--approach-noise'):
        validate(args)
