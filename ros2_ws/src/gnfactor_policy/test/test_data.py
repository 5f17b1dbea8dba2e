import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.data import (
    SampleCache,
    build_cache,
    chain_starts,
    demo_chains,
    downscale_view,
    extract_keyframes,
    fill_teacher_features,
    make_sample,
    sample_se3_augmentation,
    transform_pose,
    transform_views,
)
from gnfactor_policy.train import perception_voxelizer

from synthetic import plane_view, synthetic_episode


def test_keyframe_heuristic_on_synthetic_trajectories():
    ep = synthetic_episode()
    vel = np.stack([f.joint_velocities for f in ep.frames])
    grip = np.array([f.gripper_joint < 0.425 for f in ep.frames])
    assert extract_keyframes(vel, grip) == [9, 15, 22, 29]
    # Cool-down: a long stop gives one keyframe per cooldown window.
    vel2 = vel.copy()
    vel2[3:9] = 0
    assert extract_keyframes(vel2, grip, cooldown=4)[:2] == [3, 8]
    # Explicit marks win over the heuristic; the last frame is always a keyframe.
    marks = np.zeros(30, bool)
    marks[[5, 17]] = True
    assert extract_keyframes(vel, grip, marks) == [5, 17, 29]
    # Adjacent final keyframes: the earlier is dropped.
    g3 = np.ones(10, bool)
    g3[9] = False
    assert extract_keyframes(np.ones((10, 6)), g3) == [9]
    with pytest.raises(ValueError, match='frames'):
        extract_keyframes(np.ones((3, 6)), np.ones(4, bool))


def test_demo_chains():
    chains = demo_chains(30, [9, 15, 22, 29], 10)
    assert chains[:4] == [(0, 9, 0), (9, 15, 1), (15, 22, 2), (22, 29, 3)]
    assert (10, 15, 1) in chains and (20, 22, 2) in chains
    assert len(chains) == 4 + 3 + 2
    # Given starts (observation sets): those frames; keyframes and frames after the last skipped.
    assert chain_starts([9, 15, 22, 29], 10, [3, 9, 13, 30]) == [0, 3, 13]
    assert chain_starts([9, 15, 22, 29], 10, [9, 15]) is None
    assert demo_chains(30, [9, 15, 22, 29], 10, [13])[0] == (13, 15, 1)


def _rot_err(q1, q2):
    return (Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()


def test_se3_augmentation_is_consistent_for_any_orientation():
    cfg = GNFactorConfig.from_yaml('tiny')
    rng = np.random.default_rng(0)
    views = [plane_view()]
    for q in Rotation.random(50, random_state=3).as_quat():
        p = rng.uniform([0.5, -0.2, 0.2], [0.9, 0.2, 0.6])
        a = sample_se3_augmentation(rng, p, cfg.model.scene_bounds, cfg.data)
        yaw = np.rad2deg(Rotation.from_matrix(a[:3, :3]).as_rotvec()[2])
        assert abs(yaw) <= 45 + 1e-9 and abs(yaw / 5 - round(yaw / 5)) < 1e-9
        assert np.allclose(Rotation.from_matrix(a[:3, :3]).as_rotvec()[:2], 0)
        p2, q2 = transform_pose(a, p, q)
        v2 = transform_views(a, views)[0]
        # The keyframe seen from the moved camera is unchanged: position and full orientation.
        rel1 = np.linalg.inv(views[0].T_base_optical) @ _pose(p, q)
        rel2 = np.linalg.inv(v2.T_base_optical) @ _pose(p2, q2)
        assert np.allclose(rel1, rel2, atol=1e-9)
        lo, hi = np.array(cfg.model.scene_bounds[:3]), np.array(cfg.model.scene_bounds[3:])
        assert np.all(p2 >= lo) and np.all(p2 < hi)


def _pose(p, q):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = p
    return T


def test_augmented_sample_moves_points_and_target_together():
    cfg = GNFactorConfig.from_yaml('tiny')
    vox_fn = perception_voxelizer(cfg)
    view = plane_view(depth=0.9)  # plane at z = 0.1 m in link_base
    p = np.array([0.7, 0.0, 0.1])  # the keyframe lies on the plane
    q = Rotation.from_euler('xyz', [170, 20, 30], degrees=True).as_quat()
    s = make_sample(
        [view], [view], 'x', np.zeros(4), p, q, True, False, cfg, vox_fn, np.random.default_rng(4)
    )
    # The target cell is occupied in the augmented observation (points moved with the target).
    i, j, k = s.target.trans_index
    assert s.voxels[9, i, j, k] == 1.0
    assert abs(s.voxels[5, i, j, k] - s.position[2]) < 0.06
    # The orientation moved by the augmentation's yaw only (world z), whatever the grasp
    # orientation.
    yaw_only = Rotation.from_quat(s.quaternion) * Rotation.from_quat(q).inv()
    assert np.allclose(yaw_only.as_rotvec()[:2], 0, atol=1e-9)
    base = make_sample([view], [view], 'x', np.zeros(4), p, q, True, False, cfg, vox_fn, None)
    assert np.allclose(base.position, p)


def test_downscaled_view_keeps_projection():
    v = plane_view(width=64, height=48)
    small = downscale_view(v, (16, 12))
    assert small.rgb.shape == (12, 16, 3) and small.depth.shape == (12, 16)
    P = np.array([0.72, 0.03, 0.1, 1.0])
    pc = np.linalg.inv(v.T_base_optical) @ P
    uv_big = (v.K @ pc[:3])[:2] / pc[2]
    uv_small = (small.K @ pc[:3])[:2] / pc[2]
    assert np.allclose((uv_big + 0.5) / 4.0 - 0.5, uv_small)


def test_cache_build_resume_parallel_and_read(tmp_path):
    cfg = GNFactorConfig.from_yaml('tiny')
    eps = [synthetic_episode(seed=s) for s in range(3)]
    m = build_cache(eps[:2], str(tmp_path / 'c'), cfg, workers=0, progress=False)
    assert m['samples'] == 2 * 9
    shard = tmp_path / 'c' / m['shards'][0]['name']
    mtime = (shard / 'DONE').stat().st_mtime_ns
    m2 = build_cache(eps, str(tmp_path / 'c'), cfg, workers=2, progress=False)  # resumes, adds one
    assert m2['samples'] == 3 * 9 and (shard / 'DONE').stat().st_mtime_ns == mtime
    m3 = build_cache(eps, str(tmp_path / 'p'), cfg, workers=2, progress=False)
    assert [s['samples'] for s in m3['shards']] == [9, 9, 9]
    vox_fn = perception_voxelizer(cfg)
    ds = SampleCache(str(tmp_path / 'c'), cfg, vox_fn)
    s = ds[1]
    assert s.voxels.shape == (10, 20, 20, 20) and s.target_rgb.shape == (1, 16, 16, 3)
    assert s.instruction == 'pick up the red block'
    assert s.proprio[3] == pytest.approx((1 - 1 / 24) * 2 - 1)  # second sample: one keyframe done
    assert s.target.gripper_open == 0  # keyframe 15: gripper just closed
    aug = SampleCache(str(tmp_path / 'c'), cfg, vox_fn, augment=True)
    assert any(not np.allclose(aug[1].position, s.position) for _ in range(5))
    bad = cfg.to_dict()
    bad['model']['grid_size'] = 25
    with pytest.raises(ValueError, match='bounds/grid'):
        SampleCache(str(tmp_path / 'c'), GNFactorConfig.from_dict(bad), vox_fn)


def test_teacher_features_fill_a_cache_once_per_teacher(tmp_path):
    class MeanTeacher:
        channels, calls = 3, 0

        def __init__(self, name):
            self.name = name

        def features(self, rgb):
            MeanTeacher.calls += 1
            return np.moveaxis(rgb.astype(np.float16) / 255.0, -1, 0)  # [3, h, w]

    cfg = GNFactorConfig.from_yaml('tiny')
    build_cache([synthetic_episode(seed=0)], str(tmp_path / 'c'), cfg, progress=False)
    rgb = np.load(next((tmp_path / 'c').glob('ep_*')) / 'tgt_rgb.npy')
    assert fill_teacher_features(str(tmp_path / 'c'), MeanTeacher('a'), progress=False) == 1
    assert MeanTeacher.calls == rgb.shape[0]  # the target views, flat
    feat = np.load(next((tmp_path / 'c').glob('ep_*')) / 'tgt_feat.npy')
    assert feat.shape == rgb.shape[:1] + (3,) + rgb.shape[1:3] and feat.dtype == np.float16
    np.testing.assert_allclose(feat[1, 2], rgb[1, ..., 2] / 255.0, atol=1e-3)
    assert fill_teacher_features(str(tmp_path / 'c'), MeanTeacher('a'), progress=False) == 0
    assert fill_teacher_features(str(tmp_path / 'c'), MeanTeacher('b'), progress=False) == 1
    sample = SampleCache(str(tmp_path / 'c'), cfg, perception_voxelizer(cfg))[0]
    assert sample.target_feat is not None and sample.target_feat.shape[1] == 3


def _numbered_episode(ring_frames):
    """Return synthetic_episode with every view filled by its frame number.

    Input views i, ring views 100 + i (two per set) at ring_frames.
    """
    ep = synthetic_episode(seed=0)
    for i, f in enumerate(ep.frames):
        f.views[0].rgb[...] = i
        if i in ring_frames:
            ring = [plane_view(seed=i), plane_view(seed=i + 50)]
            for v in ring:
                v.rgb[...] = 100 + i
            f.target_views = [f.views[0]] + ring
    return ep


def _target_frames(cache_dir, cfg):
    """(frame number of the target views, number of views) of every sample."""
    ds = SampleCache(cache_dir, cfg, perception_voxelizer(cfg))
    out = []
    for k in range(len(ds)):
        rgb = ds[k].target_rgb
        i = int(rgb[0, 0, 0, 0])
        assert np.all(rgb[0] == i) and np.all(rgb[1:] == 100 + i)  # input view, then its ring
        out.append((i, len(rgb)))
    return out


def test_field_targets_are_the_observation_views_by_default(tmp_path):
    # Keyframes of synthetic_episode: 9, 15, 22, 29. Ring sets at keyframes 9, 15, 22 (collect's
    # keyframe sets) and at frames 3, 13, 19 (its observation sets): the chains start at those.
    cfg = GNFactorConfig.from_yaml('tiny')
    assert cfg.data.field_views == 'observation'
    build_cache(
        [_numbered_episode({3, 9, 13, 15, 19, 22})], str(tmp_path / 'o'), cfg, progress=False
    )
    # Frame 0 (no ring) starts a chain too: the observation of keyframe 0, its input view alone.
    assert _target_frames(str(tmp_path / 'o'), cfg) == [(0, 1), (9, 3), (15, 3), (22, 3)] + [
        (f, 3) for f in (3, 9, 15, 22, 13, 15, 22, 19, 22)
    ]
    # Without observation sets (ring views at keyframes only): chains every 10th frame, each
    # observation's own views, its ring where it has one.
    build_cache([_numbered_episode({9, 15, 22})], str(tmp_path / 'k'), cfg, progress=False)
    got = _target_frames(str(tmp_path / 'k'), cfg)
    assert [f for f, _ in got] == [0, 9, 15, 22, 10, 15, 22, 20, 22]
    assert [n for _, n in got] == [1, 3, 3, 3, 1, 3, 3, 1, 3]


def test_keyframe_field_targets_are_an_option(tmp_path):
    d = GNFactorConfig.from_yaml('tiny').to_dict()
    d['data']['field_views'] = 'keyframe'
    cfg = GNFactorConfig.from_dict(d)
    build_cache(
        [_numbered_episode({3, 9, 13, 15, 19, 22})], str(tmp_path / 'c'), cfg, progress=False
    )
    got = _target_frames(str(tmp_path / 'c'), cfg)
    assert [f for f, _ in got] == [9, 15, 22, 29, 15, 22, 29, 22, 29]  # the future
    assert [n for _, n in got] == [3, 3, 3, 1, 3, 3, 1, 3, 1]
    # A cache made for one choice is refused under the other, by name.
    with pytest.raises(ValueError, match="field targets are 'keyframe' views"):
        SampleCache(
            str(tmp_path / 'c'), GNFactorConfig.from_yaml('tiny'), perception_voxelizer(cfg)
        )
    # A resumed build with the other choice builds the shard again instead of reusing it.
    build_cache(
        [_numbered_episode({3, 9, 13, 15, 19, 22})],
        str(tmp_path / 'c'),
        GNFactorConfig.from_yaml('tiny'),
        progress=False,
    )
    assert _target_frames(str(tmp_path / 'c'), GNFactorConfig.from_yaml('tiny'))[:5] == [
        (0, 1), (9, 3), (15, 3), (22, 3), (3, 3)
    ]  # fmt: skip
    with pytest.raises(ValueError, match='data.field_views must be observation or keyframe'):
        d['data']['field_views'] = 'future'
        GNFactorConfig.from_dict(d)
