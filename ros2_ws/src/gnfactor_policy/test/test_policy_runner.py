"""Core of the act node (no rclpy): checkpoint loading, cloud -> keyframe, the episode loop."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from gnfactor_perception.voxel_cloud import VOXEL_CLOUD_FIELDS, pack_voxel_cloud
from gnfactor_perception.voxelization import SparseVoxels, VoxelGridSpec, sparse_to_dense
from gnfactor_policy.action import index_to_position, refine_position
from gnfactor_policy.card import ModelCard, TrainedInstructions, write_card
from gnfactor_policy.checkpoint import save_checkpoint
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.model import GNFactorModel, decode_outputs
from gnfactor_policy.policy_runner import (
    STATUS_ABORTED,
    STATUS_SUCCEEDED,
    EpisodeLoop,
    InputError,
    Phase,
    PolicyRunner,
    axes_segments,
    drive_joint_from_joint_state,
    fold_batchnorm,
    in_scene,
    probability_colours,
    proprio_from_drive_joint,
    voxelizer_mismatch,
)

BOUNDS = [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
S = 1_000_000_000  # ns per second


@pytest.fixture(scope='module')
def tiny():
    cfg = GNFactorConfig.from_yaml('tiny')
    torch.manual_seed(0)
    model = GNFactorModel(cfg, with_field=False)
    # Non-trivial BatchNorm statistics, so folding them is really exercised.
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm3d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    return cfg, model.eval()


@pytest.fixture(scope='module')
def checkpoint(tiny, tmp_path_factory):
    cfg, model = tiny
    return save_checkpoint(tmp_path_factory.mktemp('ck') / 'tiny', model, cfg)


def random_sparse(spec: VoxelGridSpec, n: int, seed: int = 0) -> SparseVoxels:
    rng = np.random.default_rng(seed)
    idx = np.unique(rng.integers(0, spec.num_cells, n))
    xyz = spec.cell_centres(spec.unravel_index(idx)).astype(np.float32)
    return SparseVoxels(
        idx, np.ones(len(idx), np.int64), rng.uniform(-1, 1, (len(idx), 3)).astype(np.float32), xyz
    )


def cloud_msg(sparse: SparseVoxels, spec: VoxelGridSpec, frame_id: str = 'link_base'):
    """Return a PointCloud2-like object in the /gnfactor/voxels layout."""
    points = pack_voxel_cloud(sparse, spec)
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=frame_id),
        data=points.tobytes(),
        fields=VOXEL_CLOUD_FIELDS,
        point_step=40,
        width=len(points),
        height=1,
        is_bigendian=False,
    )


def test_folding_batchnorm_keeps_the_outputs(tiny):
    cfg, model = tiny
    folded = GNFactorModel(cfg, with_field=False).eval()
    folded.load_state_dict(model.state_dict())
    assert fold_batchnorm(folded) == 10  # 7 ConvBNAct + 3 DeconvBNAct in the UNet
    x = torch.from_numpy(
        sparse_to_dense(
            random_sparse(VoxelGridSpec(tuple(BOUNDS), 20), 600), VoxelGridSpec(tuple(BOUNDS), 20)
        )
    )[None]
    pro, lang = torch.rand(1, 4), torch.randn(1, 77, cfg.language.width)
    with torch.no_grad():
        a, b = model(x, pro, lang), folded(x, pro, lang)
    for key in ('trans', 'rot', 'grip', 'coll', 'volume'):
        torch.testing.assert_close(a[key], b[key], rtol=1e-4, atol=1e-4)


def test_prediction_is_the_models_argmax_decoded(tiny, checkpoint):
    cfg, model = tiny
    runner = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, top_k=5)
    sparse = random_sparse(runner.spec, 800, seed=3)
    pred = runner.predict(sparse, 'open the top drawer', 0.85, 3)
    # The same observation, proprio and language through the unfolded model directly.
    x = torch.from_numpy(sparse_to_dense(sparse, runner.spec))[None]
    pro = torch.tensor([[0.0, 0.85, 0.85, (1 - 3 / 24) * 2 - 1]])
    with torch.no_grad():
        out = model(x, pro, runner.encoder.encode(['open the top drawer']))
    target = decode_outputs(out)[0]
    np.testing.assert_array_equal(pred.trans_index, target.trans_index)
    np.testing.assert_allclose(
        pred.keyframe.position, index_to_position(target.trans_index, BOUNDS, 20)
    )
    assert pred.keyframe.gripper_open == bool(target.gripper_open)
    assert in_scene(pred.keyframe.position, runner.spec)
    assert np.isclose(np.linalg.norm(pred.keyframe.quaternion), 1.0)
    # Top cells: most probable first, the first one is the argmax cell, probabilities of a softmax.
    assert pred.top_positions.shape == (5, 3) and np.all(np.diff(pred.top_probabilities) <= 0)
    np.testing.assert_allclose(pred.top_positions[0], pred.keyframe.position)
    assert 0 < pred.top_probabilities.sum() <= 1.0
    # The cloud round trip gives the same observation (and the dense buffer is reused correctly).
    again = runner.predict(
        runner.decode_cloud(cloud_msg(sparse, runner.spec)), 'open the top drawer', 0.85, 3
    )
    np.testing.assert_array_equal(again.trans_index, pred.trans_index)
    assert len(runner.encoder) == 1  # the instruction was encoded once


def test_refined_translation_is_the_probability_weighted_window(tiny, checkpoint):
    cfg, model = tiny
    plain = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20)
    refined = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, refine_radius=1)
    sparse = random_sparse(plain.spec, 800, seed=3)
    a = plain.predict(sparse, 'open the top drawer', 0.85, 3)
    b = refined.predict(sparse, 'open the top drawer', 0.85, 3)
    np.testing.assert_array_equal(
        a.trans_index, b.trans_index
    )  # same argmax; only the decoding differs
    x = torch.from_numpy(sparse_to_dense(sparse, plain.spec))[None]
    pro = torch.tensor([[0.0, 0.85, 0.85, (1 - 3 / 24) * 2 - 1]])
    with torch.no_grad():
        logits = model(x, pro, plain.encoder.encode(['open the top drawer']))['trans'][0].flatten()
    probs = torch.softmax(logits, 0).reshape(20, 20, 20).numpy()
    np.testing.assert_allclose(
        b.keyframe.position, refine_position(probs, a.trans_index, 1, BOUNDS), atol=1e-6
    )
    cell = (np.array(BOUNDS[3:]) - np.array(BOUNDS[:3])) / 20
    assert np.all(np.abs(b.keyframe.position - a.keyframe.position) <= cell + 1e-9)
    assert not np.allclose(
        b.keyframe.position, a.keyframe.position
    )  # an untrained model is not one-hot
    with pytest.raises(ValueError, match='refinement radius'):
        PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, refine_radius=-1)


def test_bf16_runs_on_cpu_and_fp16_is_refused(checkpoint):
    runner = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, precision='bf16')
    pred = runner.predict(random_sparse(runner.spec, 500), 'push the red button', 0.0, 0)
    assert in_scene(pred.keyframe.position, runner.spec)
    with pytest.raises(ValueError, match='fp16 needs a CUDA device'):
        PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, precision='fp16')
    with pytest.raises(ValueError, match='precision must be one of'):
        PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, precision='int8')


def test_bad_checkpoints_are_refused_with_the_reason(checkpoint, tmp_path):
    with pytest.raises(FileNotFoundError, match='no checkpoint given'):
        PolicyRunner.from_checkpoint('')
    with pytest.raises(FileNotFoundError, match='no such directory'):
        PolicyRunner.from_checkpoint(str(tmp_path / 'missing'))
    with pytest.raises(
        ValueError, match=r"the voxelizer's grid size 100 differs from the checkpoint's 20"
    ):
        PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 100)
    with pytest.raises(ValueError, match='scene bounds .* differ'):
        PolicyRunner.from_checkpoint(str(checkpoint), [0.0, -0.5, 0.0, 1.0, 0.5, 1.0], 20)
    import shutil

    bad = shutil.copytree(checkpoint, tmp_path / 'corrupted')
    weights = bad / 'model.safetensors'
    data = bytearray(weights.read_bytes())
    data[-10] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ValueError, match='sha256 .* corrupted'):
        PolicyRunner.from_checkpoint(str(bad), BOUNDS, 20)


def test_clouds_made_with_other_bounds_or_frames_are_refused(checkpoint):
    runner = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20)
    other = VoxelGridSpec((0.0, -0.5, 0.0, 1.0, 0.5, 1.0), 20)  # shifted 20 cm in x
    with pytest.raises(
        ValueError, match='do not lie in their cells.*scene_bounds/grid_size may differ'
    ):
        runner.decode_cloud(cloud_msg(random_sparse(other, 300), other))
    finer = VoxelGridSpec(tuple(BOUNDS), 40)
    with pytest.raises(ValueError, match='outside a grid of 20'):
        runner.decode_cloud(cloud_msg(random_sparse(finer, 3000), finer))
    with pytest.raises(ValueError, match="frame_id is 'world'"):
        runner.decode_cloud(cloud_msg(random_sparse(runner.spec, 10), runner.spec, 'world'))


def test_proprio_matches_the_training_convention():
    cfg = GNFactorConfig.from_yaml('tiny')  # threshold 0.425, L = 25, fingers clipped to [0, 0.85]
    np.testing.assert_allclose(proprio_from_drive_joint(0.0, 0, cfg), [1.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(proprio_from_drive_joint(0.85, 24, cfg), [0.0, 0.85, 0.85, -1.0])
    np.testing.assert_allclose(
        proprio_from_drive_joint(0.3, 12, cfg), [1.0, 0.3, 0.3, 0.0], atol=1e-6
    )
    np.testing.assert_allclose(proprio_from_drive_joint(0.9, 30, cfg), [0.0, 0.85, 0.85, -1.0])


def test_voxelizer_diagnostics_comparison():
    spec = VoxelGridSpec(tuple(BOUNDS), 100)
    assert voxelizer_mismatch({'scene_bounds': str(BOUNDS), 'grid_size': '100'}, spec) is None
    assert voxelizer_mismatch({'frames_out': '3'}, spec) is None
    msg = voxelizer_mismatch(
        {'scene_bounds': '[0.0, -0.5, 0.0, 1.0, 0.5, 1.0]', 'grid_size': '50'}, spec
    )
    assert 'grid_size 50' in msg and 'scene_bounds [0.0' in msg
    assert 'not a list' in voxelizer_mismatch({'scene_bounds': 'oops'}, spec)


def test_scene_and_marker_geometry():
    spec = VoxelGridSpec(tuple(BOUNDS), 20)
    assert in_scene([0.5, 0.0, 0.2], spec) and not in_scene([1.2, 0.0, 0.2], spec)
    assert not in_scene([0.5, float('nan'), 0.2], spec)
    seg = axes_segments([0.5, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], 0.1)  # 180 deg about x: tool z down
    np.testing.assert_allclose(seg[2, 1], [0.5, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(seg[0, 1], [0.6, 0.0, 0.2], atol=1e-12)
    c = probability_colours([0.5, 0.25, 0.0])
    np.testing.assert_allclose(c[0], [1.0, 0.0, 0.0, 0.9])
    np.testing.assert_allclose(c[2, :3], [0.0, 0.0, 1.0])


def _ready(loop: EpisodeLoop, t: int, cloud_t: int) -> None:
    loop.on_joint_state(0.0, t)
    loop.on_observation('cloud', cloud_t)


def test_loop_runs_keyframes_until_the_budget():
    loop = EpisodeLoop(budget=2, max_joint_state_age_ns=S // 2, status_timeout_ns=10 * S)
    assert loop.take_job(0) is None and not loop.active
    assert loop.start('push the button', 10 * S)[0].data['event'] == 'started'
    _ready(loop, 10 * S, 9 * S)  # a cloud from before the episode started is stale
    assert loop.take_job(10 * S) is None and 'after the episode start' in loop.waiting_for(10 * S)
    loop.on_observation('cloud', 11 * S)
    loop.on_joint_state(0.0, 11 * S)
    job = loop.take_job(11 * S)
    assert job.keyframe_index == 0 and loop.phase is Phase.INFERRING
    assert loop.issued(job, (12, 0), 12 * S) and loop.phase is Phase.WAIT_STATUS
    assert loop.on_status((99, 0), STATUS_SUCCEEDED, 13 * S) == []  # someone else's keyframe
    assert loop.on_status((12, 0), 2, 13 * S) == [] and loop.phase is Phase.WAIT_STATUS  # EXECUTING
    assert loop.on_status((12, 0), STATUS_ABORTED, 14 * S) == []  # ABORTED: the loop goes on
    assert loop.keyframe_index == 1 and loop.phase is Phase.WAIT_OBSERVATION
    loop.on_joint_state(0.0, 14 * S)
    assert loop.take_job(14 * S) is None  # the cloud of 11 s predates the keyframe's end (14 s)
    assert 'after the last keyframe' in loop.waiting_for(14 * S)
    loop.on_observation('cloud', 14 * S + 1)
    job = loop.take_job(14 * S + 2)
    assert job.keyframe_index == 1
    assert loop.issued(job, (15, 0), 15 * S)
    (event,) = loop.on_status((15, 0), STATUS_SUCCEEDED, 16 * S)
    assert event.data['reason'] == 'budget' and event.data['outcomes'] == ['ABORTED', 'SUCCEEDED']
    assert not loop.active and loop.issued_total == 2


def test_a_new_budget_counts_from_the_next_episode():
    # act's keyframe_budget may be set at run time (evaluate sets each task's own): the running
    # episode keeps the budget it started with, the next one takes the new one.
    loop = EpisodeLoop(budget=3, max_joint_state_age_ns=S, status_timeout_ns=10 * S)
    assert loop.start('x', 0)[0].data['budget'] == 3
    loop.budget = 1
    _ready(loop, 1, 1)
    assert loop.issued(loop.take_job(1), (2, 0), 2)
    assert loop.on_status((2, 0), STATUS_SUCCEEDED, 3) == []  # 1 of 3: goes on
    assert loop.active and loop.keyframe_index == 1
    events = loop.start('y', 4)
    assert [e.data['event'] for e in events] == ['finished', 'started']
    assert events[1].data['budget'] == 1
    _ready(loop, 5, 5)
    assert loop.issued(loop.take_job(5), (6, 0), 6)
    (event,) = loop.on_status((6, 0), STATUS_SUCCEEDED, 7)
    assert event.data['reason'] == 'budget' and event.data['keyframes'] == 1


def test_loop_needs_recent_joint_states():
    loop = EpisodeLoop(budget=3, max_joint_state_age_ns=S // 2, status_timeout_ns=10 * S)
    loop.start('x', 0)
    loop.on_observation('cloud', 1)
    assert '/joint_states with drive_joint' in loop.waiting_for(S)
    loop.on_joint_state(0.4, 0)
    assert 'recent /joint_states' in loop.waiting_for(S)
    loop.on_joint_state(0.4, S)
    assert loop.take_job(S).drive_joint == pytest.approx(0.4)


def test_estop_or_new_instruction_during_inference_drops_the_result():
    loop = EpisodeLoop(budget=3, max_joint_state_age_ns=S, status_timeout_ns=10 * S)
    loop.start('x', 0)
    _ready(loop, 1, 1)
    job = loop.take_job(1)
    (event,) = loop.set_estop(True, 2)
    assert event.data['reason'] == 'estop'
    assert not loop.issued(job, (3, 0), 3)  # nothing may be published
    assert loop.start('y', 4)[0].data == {
        'event': 'refused',
        'instruction': 'y',
        'reason': 'estop active',
    }
    loop.set_estop(False, 5)
    loop.start('y', 6)
    _ready(loop, 7, 7)
    job = loop.take_job(7)
    events = loop.start('z', 8)
    assert [e.data['event'] for e in events] == ['finished', 'started']
    assert events[0].data['reason'] == 'new instruction' and not loop.issued(job, (9, 0), 9)
    assert loop.start('', 10)[0].data['reason'] == 'instruction cleared' and not loop.active


def test_a_keyframe_without_any_status_is_resent_until_one_arrives():
    loop = EpisodeLoop(
        budget=2, max_joint_state_age_ns=S, status_timeout_ns=10 * S, resend_period_ns=S
    )
    loop.start('x', 0)
    _ready(loop, 1, 1)
    assert not loop.due_resend(1)  # nothing in flight
    loop.issued(loop.take_job(1), (1, 0), S)
    assert not loop.due_resend(2 * S - 1)
    assert loop.due_resend(2 * S) and loop.resends == 1
    assert not loop.due_resend(2 * S + 1)  # one repeat per period
    assert loop.due_resend(3 * S) and loop.resends == 2
    assert loop.on_status((99, 0), 2, 3 * S + 1) == []  # another keyframe's status is no answer
    assert loop.due_resend(4 * S)
    loop.on_status((1, 0), 2, 4 * S + 1)  # EXECUTING: the motion node has it
    assert not loop.due_resend(9 * S)
    loop.on_status((1, 0), STATUS_SUCCEEDED, 9 * S)
    _ready(loop, 10 * S, 10 * S)
    loop.issued(loop.take_job(10 * S), (10, 0), 10 * S)
    assert loop.resends == 0 and loop.due_resend(11 * S)  # each keyframe starts unanswered
    loop.set_estop(True, 11 * S + 1)
    assert not loop.due_resend(20 * S)  # nothing is repeated after an estop
    never = EpisodeLoop(
        budget=1, max_joint_state_age_ns=S, status_timeout_ns=10 * S, resend_period_ns=0
    )
    never.start('x', 0)
    _ready(never, 1, 1)
    never.issued(never.take_job(1), (1, 0), S)
    assert not never.due_resend(5 * S)


def test_missing_status_and_failed_inference_end_the_episode():
    loop = EpisodeLoop(budget=3, max_joint_state_age_ns=S, status_timeout_ns=2 * S)
    loop.start('x', 0)
    _ready(loop, 1, 1)
    loop.issued(loop.take_job(1), (1, 0), S)
    assert loop.check_timeouts(2 * S) == []
    (event,) = loop.check_timeouts(3 * S + 1)
    assert event.data['reason'].startswith('error: no SUCCEEDED/ABORTED')
    loop.start('x', 4 * S)
    _ready(loop, 5 * S, 5 * S)
    (event,) = loop.failed(loop.take_job(5 * S), 'inference failed', 5 * S)
    assert event.data['reason'] == 'error: inference failed' and not loop.active
    with pytest.raises(ValueError, match='budget'):
        EpisodeLoop(budget=0, max_joint_state_age_ns=S, status_timeout_ns=S)


def test_the_runners_instruction_cache_is_bounded(checkpoint):
    runner = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20, instruction_cache_size=4)
    for i in range(50):
        runner.instruction_features(f'push button number {i}')
    assert (
        len(runner.encoder) == 4 and runner.encoder.nbytes == 4 * 77 * runner.cfg.language.width * 4
    )
    assert (
        'push button number 49' in runner.encoder and 'push button number 45' not in runner.encoder
    )


def test_joint_states_that_are_no_gripper_reading_are_refused():
    cfg = GNFactorConfig.from_yaml('tiny')
    assert drive_joint_from_joint_state(['joint1', 'drive_joint'], [0.3, 0.42], cfg) == 0.42
    assert (
        drive_joint_from_joint_state(['drive_joint'], [-0.05], cfg) == -0.05
    )  # noise: clipped later
    bad = [
        (['joint1', 'drive_joint'], [0.1], 'lengths', 'name has 2 entries but position has 1'),
        (['joint1'], [0.1], 'missing', r"no drive_joint in name \['joint1'\]"),
        (['drive_joint', 'drive_joint'], [0.1, 0.2], 'duplicate', 'named 2 times'),
        (['drive_joint'], [float('nan')], 'nan', 'drive_joint position is nan'),
        (['drive_joint'], [float('inf')], 'inf', 'drive_joint position is inf'),
        (['drive_joint'], [5.0], 'range', r'position 5 rad is outside \[-0.10, 0.95\]'),
    ]
    for names, positions, kind, reason in bad:
        with pytest.raises(InputError, match=reason) as info:
            drive_joint_from_joint_state(names, positions, cfg)
        assert info.value.kind == kind
    many = [f'j{i}' for i in range(1000)]
    with pytest.raises(
        InputError, match=r"'j9', '...'\]$"
    ):  # a long name list is cut in the message
        drive_joint_from_joint_state(many, [0.0] * 1000, cfg)


def test_too_long_instructions_are_refused_and_change_nothing():
    loop = EpisodeLoop(
        budget=2, max_joint_state_age_ns=S, status_timeout_ns=10 * S, max_instruction_length=20
    )
    assert loop.start('push the red button', S)[0].data['event'] == 'started'
    events = loop.start('push ' * 100, 2 * S)
    assert [e.data['event'] for e in events] == ['refused']
    assert (
        events[0].data['reason']
        == 'instruction too long: 500 characters, at most 20 (max_instruction_length)'
    )
    assert len(events[0].data['instruction']) == 83
    assert loop.active and loop.instruction == 'push the red button' and loop.episode == 1
    with pytest.raises(ValueError, match='max_instruction_length must be >= 1'):
        EpisodeLoop(
            budget=1, max_joint_state_age_ns=S, status_timeout_ns=S, max_instruction_length=0
        )


def test_untrained_instructions_are_flagged_with_the_nearest_or_refused():
    trained = TrainedInstructions(['push the lime button', 'push the gray button'])
    loop = EpisodeLoop(
        budget=2, max_joint_state_age_ns=S, status_timeout_ns=10 * S, trained=trained
    )
    ev = loop.start('Push the lime button.', S)[0].data
    assert ev['event'] == 'started' and ev['trained'] is True and 'nearest_trained' not in ev
    ev = loop.start('push the red button', 2 * S)[-1].data
    assert ev['event'] == 'started' and ev['trained'] is False and loop.active
    assert sorted(ev['nearest_trained']) == ['push the gray button', 'push the lime button']
    # Refusing: no episode starts, and a running (trained) one goes on as with a too-long one.
    strict = EpisodeLoop(
        budget=2,
        max_joint_state_age_ns=S,
        status_timeout_ns=10 * S,
        trained=trained,
        refuse_unknown=True,
    )
    assert strict.start('push the gray button', S)[0].data['event'] == 'started'
    events = strict.start('push the red button', 2 * S)
    assert [e.data['event'] for e in events] == ['refused']
    assert 'not an instruction the checkpoint was trained on' in events[0].data['reason']
    assert "'push the gray button'" in events[0].data['reason']
    assert strict.active and strict.instruction == 'push the gray button' and strict.episode == 1
    # Without a card nothing is checked.
    plain = EpisodeLoop(budget=2, max_joint_state_age_ns=S, status_timeout_ns=10 * S)
    assert 'trained' not in plain.start('push the red button', S)[0].data


def test_clouds_stamped_in_the_future_are_no_observation():
    loop = EpisodeLoop(budget=2, max_joint_state_age_ns=S, status_timeout_ns=10 * S)
    assert loop.cloud_stamp_problem(10 * S + S // 2, 10 * S) is None
    assert "100 s after this node's clock" in loop.cloud_stamp_problem(110 * S, 10 * S)


def test_clouds_with_nan_or_out_of_range_values_are_refused(checkpoint):
    runner = PolicyRunner.from_checkpoint(str(checkpoint), BOUNDS, 20)
    good = random_sparse(runner.spec, 50)
    cases = [
        ('xyz', float('nan'), 'points with a NaN or infinite x, y or z'),
        ('rgb', float('nan'), 'mean_r, mean_g, mean_b are not finite values in'),
        ('rgb', 3.0, 'mean_r, mean_g, mean_b are not finite values in'),
        ('counts', 0, 'count 0'),
    ]
    for name, value, reason in cases:
        arrays = {'xyz': good.xyz.copy(), 'rgb': good.rgb.copy(), 'counts': good.counts.copy()}
        arrays[name].flat[7] = value
        bad = SparseVoxels(good.indices, arrays['counts'], arrays['rgb'], arrays['xyz'])
        with pytest.raises(ValueError, match=reason):
            runner.decode_cloud(cloud_msg(bad, runner.spec))


def test_voxelizer_diagnostics_that_cannot_be_parsed_are_a_mismatch():
    spec = VoxelGridSpec(tuple(BOUNDS), 100)
    assert 'characters long' in voxelizer_mismatch({'scene_bounds': '[' * 100000}, spec)
    assert 'not a list' in voxelizer_mismatch({'scene_bounds': '[' * 99 + ']' * 99}, spec)
    assert 'not a list' in voxelizer_mismatch({'scene_bounds': "{'a': 1}"}, spec)
    assert 'not an integer' in voxelizer_mismatch({'grid_size': '1e9'}, spec)
    assert 'scene_bounds [inf' in voxelizer_mismatch(
        {'scene_bounds': '[1e999, 0, 0, 1, 1, 1]'}, spec
    )


def test_the_runner_reads_the_checkpoints_card_and_refuses_one_of_other_weights(tiny, tmp_path):
    cfg, model = tiny
    card = ModelCard(
        config={'name': 'tiny'},
        data={'tasks': [{'task': 't', 'instructions': ['push the lime button']}]},
    )
    path = save_checkpoint(tmp_path / 'with_card', model, cfg, card=card)
    runner = PolicyRunner.from_checkpoint(str(path))
    assert runner.card.instructions() == ['push the lime button']
    assert (
        runner.card.model_sha256 == json.loads((path / 'manifest.json').read_text())['model_sha256']
    )
    assert (
        PolicyRunner.from_checkpoint(str(save_checkpoint(tmp_path / 'no', model, cfg))).card is None
    )
    card.model_sha256 = 'ef' * 32
    write_card(path, card)
    with pytest.raises(ValueError, match='belongs to another checkpoint'):
        PolicyRunner.from_checkpoint(str(path))


def test_the_loop_carries_the_last_reached_gripper_command_into_the_next_job():
    loop = EpisodeLoop(budget=4, max_joint_state_age_ns=S, status_timeout_ns=10 * S)

    def step(t: int, gripper_open: bool, status: int):
        loop.on_observation(object(), t * S)
        loop.on_joint_state(0.3, t * S)
        job = loop.take_job(t * S)
        assert loop.issued(job, (t, 0), t * S, gripper_open)
        loop.on_status((t, 0), status, t * S + 1)
        return job

    loop.start('pick up the cup', 0)
    assert step(1, False, 4).commanded_open is None  # keyframe 0: nothing reached yet
    assert step(2, True, 6).commanded_open is False  # after the grasp SUCCEEDED (4)
    assert step(3, True, 4).commanded_open is False  # the open keyframe was ABORTED (6)
    loop.on_observation(object(), 4 * S)
    loop.on_joint_state(0.0, 4 * S)
    assert loop.take_job(4 * S).commanded_open is True
    loop.start('pick up the plate', 5 * S)  # a new episode starts from drive_joint again
    loop.on_observation(object(), 6 * S)
    loop.on_joint_state(0.0, 6 * S)
    assert loop.take_job(6 * S).commanded_open is None


def test_auto_precision_is_bf16_only_where_the_hardware_runs_it(monkeypatch):
    import torch

    from gnfactor_policy.policy_runner import resolve_precision

    assert resolve_precision('cpu', 'fp32') == 'fp32' and resolve_precision('cpu', 'bf16') == 'bf16'
    for native, want in ((True, 'bf16'), (False, 'fp32')):  # AVX-512/AMX or not (Zen 3: not)
        monkeypatch.setattr(torch.ops.mkldnn, '_is_mkldnn_bf16_supported', lambda n=native: n)
        assert resolve_precision('cpu', 'auto') == want
    monkeypatch.setattr(torch.cuda, 'is_available', lambda: False)
    assert resolve_precision('cuda', 'auto') == 'fp32'
