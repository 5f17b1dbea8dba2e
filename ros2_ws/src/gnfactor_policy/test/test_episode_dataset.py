"""Core tests of gnfactor_policy.episode_dataset: recorder bags -> Episodes -> cached samples.

The bags are written with the recorder's own EpisodeWriter (no ROS), with the topics and
timing of an expert episode: camera frames at 10 Hz, joint states at 100 Hz, keyframes sent on
/gnfactor/keyframe/{pose,gripper}, a mark on /gnfactor/episode/event when each is reached, and
a ring of NeRF views after each mark.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gnfactor_episodes import episode_bag as eb
from gnfactor_policy import episode_dataset as ed
from gnfactor_policy.action import position_to_index
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.data import SampleCache
from gnfactor_policy.train import perception_voxelizer
from xarm_motion.kinematics import ArmKinematics

TS = eb.typestore()
T = TS.types
S = 1_000_000_000
W, H = 32, 24
K = [30.0, 0.0, 15.5, 0.0, 30.0, 11.5, 0.0, 0.0, 1.0]
# Camera 0.8 m above (0.5, 0, 0), looking straight down (optical z = -world z) at z = 0.1.
CAM_Q = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])).as_quat().tolist()
CALIB = {
    'extrinsics': {
        'parent_frame': 'link_base',
        'child_frame': 'camera_color_optical_frame',
        'translation': [0.5, 0.0, 0.8],
        'rotation_xyzw': CAM_Q,
    }
}
HOME = np.array([0.0, -0.453, -0.9601, 0.0, 1.4132, 0.0])
KEYFRAMES = [  # (sent s, reached s, position, gripper_open, ignore_collisions)
    (0.35, 0.9, [0.45, 0.05, 0.15], False, True),
    (0.95, 1.6, [0.45, 0.05, 0.05], False, False),
    (1.65, 2.3, [0.55, -0.10, 0.20], True, True),
]
DOWN = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])).as_quat()
NERF_VIEWS = 2


def _header(t_ns: int, frame: str = 'cam'):
    return T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](t_ns // S, t_ns % S), frame)


def _ser(msg, kind: str) -> bytes:
    return TS.serialize_cdr(msg, kind)


def _images(t_ns: int, shade: int, frame: str = 'cam') -> tuple[bytes, bytes, bytes]:
    color = T['sensor_msgs/msg/Image'](
        _header(t_ns, frame), H, W, 'rgb8', 0, W * 3, np.full(H * W * 3, shade, np.uint8)
    )
    depth = np.full((H, W), 700, np.uint16).view(np.uint8).reshape(-1)
    depth_msg = T['sensor_msgs/msg/Image'](_header(t_ns, frame), H, W, '16UC1', 0, W * 2, depth)
    roi = T['sensor_msgs/msg/RegionOfInterest'](0, 0, 0, 0, False)
    info = T['sensor_msgs/msg/CameraInfo'](
        _header(t_ns, frame),
        H,
        W,
        'plumb_bob',
        np.zeros(5),
        np.array(K),
        np.eye(3).reshape(-1),
        np.zeros(12),
        0,
        0,
        roi,
    )
    return (
        _ser(color, 'sensor_msgs/msg/Image'),
        _ser(depth_msg, 'sensor_msgs/msg/Image'),
        _ser(info, 'sensor_msgs/msg/CameraInfo'),
    )


def _pose(t_ns: int, position, quat) -> bytes:
    P = T['geometry_msgs/msg/Point'](*map(float, position))
    Q = T['geometry_msgs/msg/Quaternion'](*map(float, quat))
    msg = T['geometry_msgs/msg/PoseStamped'](
        _header(t_ns, 'link_base'), T['geometry_msgs/msg/Pose'](P, Q)
    )
    return _ser(msg, 'geometry_msgs/msg/PoseStamped')


def _joints(t_ns: int, names, position, velocity) -> bytes:
    msg = T['sensor_msgs/msg/JointState'](
        _header(t_ns, ''),
        list(names),
        np.asarray(position, float),
        np.asarray(velocity, float),
        np.zeros(0),
    )
    return _ser(msg, 'sensor_msgs/msg/JointState')


def _string(text: str) -> bytes:
    return _ser(T['std_msgs/msg/String'](text), 'std_msgs/msg/String')


def joint_trajectory(t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Arm joints (moving between keyframes, at rest around each reach), velocity, drive."""
    q = HOME.copy()
    v = np.zeros(6)
    for sent, reached, _, grip_open, _ in KEYFRAMES:
        if sent <= t < reached - 0.2:  # moving, then 0.2 s of gripper action at rest
            v[0] = 0.5
        q[0] += 0.5 * np.clip(t - sent, 0.0, reached - 0.2 - sent)
    drive = 0.0
    for sent, reached, _, grip_open, _ in KEYFRAMES:
        if t >= reached - 0.2:
            drive = 0.0 if grip_open else 0.3  # fingers stopped by an object at 0.3 rad
    return q, v, drive


def _ring(t: int, shades: list[int], kind: str) -> list[tuple[str, int, bytes]]:
    """One ring set under stamp t (view k: frame_id <kind>_<k>, colour shades[k])."""
    msgs = []
    for view, shade in enumerate(shades):
        c, d, info = _images(t, shade, f'{kind}_{view}')
        msgs += [
            (
                f'{ed.NERF}/pose',
                t + 1,
                _pose(
                    t,
                    [0.5 + view, 0.7, 0.5],
                    Rotation.from_euler('x', 120, degrees=True).as_quat(),
                ),
            ),
            (f'{ed.NERF}/camera_info', t + 2, info),
            (f'{ed.NERF}/depth', t + 3, d),
            (f'{ed.NERF}/color', t + 4, c),
        ]
    return msgs


def write_bag(
    out_dir,
    *,
    expert: bool = True,
    marks: bool = True,
    nerf: bool = True,
    metadata: dict | None = None,
    arm_joints=ed.ARM_JOINTS,
    late_marks: str = '',
    mark_times: list[float] | None = None,
    observation_every: int = 0,
) -> str:
    """One recorded episode (see the module docstring); returns the bag path.

    observation_every N: an observation ring set (frame_id nerf_obs_view_<k>, shade 100 + i / N
    for camera frame i) under the stamp of every N-th camera frame, as the sim's
    nerf_observation_every renders them.

    Arm joints after joint_trajectory's six (an xArm7's joint7) stand still at 0.7 rad.
    late_marks 'timed' / 'untimed': the recorder receives every mark at the end (as under load),
    with / without the event's own `time`.
    """
    topics = {
        ed.COLOR: 'sensor_msgs/msg/Image',
        ed.DEPTH: 'sensor_msgs/msg/Image',
        ed.INFO: 'sensor_msgs/msg/CameraInfo',
        ed.JOINTS: 'sensor_msgs/msg/JointState',
        ed.KF_POSE: 'geometry_msgs/msg/PoseStamped',
        ed.KF_GRIPPER: 'sensor_msgs/msg/JointState',
        ed.EVENT: 'std_msgs/msg/String',
        ed.INSTRUCTION: 'std_msgs/msg/String',
        **{
            t: (
                'geometry_msgs/msg/PoseStamped'
                if k == 'pose'
                else 'sensor_msgs/msg/CameraInfo'
                if k == 'info'
                else 'sensor_msgs/msg/Image'
            )
            for t, k in ed.NERF_TOPICS.items()
        },
    }
    path = eb.new_episode_path(out_dir)
    meta = {
        'task': 'slide_block',
        'variation': 0,
        'seed': 3,
        'success': True,
        'instruction': 'slide the block to green target',
        'camera_calibration': CALIB,
        **(metadata or {}),
    }
    w = eb.EpisodeWriter(path, metadata=meta, min_free_bytes=0, reserve_bytes=0)
    w.start({t: (m, eb.qos_profile(False)) for t, m in topics.items()}, start_ns=0)
    msgs: list[tuple[str, int, bytes]] = [(ed.INSTRUCTION, 0, _string(meta['instruction']))]
    end = KEYFRAMES[-1][1] + 0.3
    names = list(arm_joints) + [ed.GRIPPER_JOINT]
    still = [0.7] * (len(arm_joints) - len(HOME))
    for i in range(int(end * 100)):
        t = i * 0.01
        q, v, drive = joint_trajectory(t)
        position, velocity = [*q, *still, drive], [*v, *[0.0] * len(still), 0.0]
        msgs.append((ed.JOINTS, int(t * S), _joints(int(t * S), names, position, velocity)))
    for i in range(int(end * 10)):
        t = int(i * 0.1 * S) + 1000  # received just after the joint state of that instant
        c, d, info = _images(t, 10 + i)
        msgs += [(ed.COLOR, t, c), (ed.DEPTH, t + 10, d), (ed.INFO, t + 20, info)]
        if observation_every and i % observation_every == 0:
            msgs += _ring(t, [100 + i // observation_every] * NERF_VIEWS, 'nerf_obs_view')
    for k, (sent, reached, position, grip_open, ignore) in enumerate(KEYFRAMES):
        stamp = int(sent * S)
        if expert:
            msgs.append((ed.KF_POSE, stamp, _pose(stamp, position, DOWN)))
            msgs.append(
                (
                    ed.KF_GRIPPER,
                    stamp,
                    _joints(
                        stamp,
                        ['gripper_open', 'ignore_collisions'],
                        [float(grip_open), float(ignore)],
                        [],
                    ),
                )
            )
        if marks:
            event = {
                'event': 'keyframe',
                'index': k,
                'source': 'expert',
                'stamp': [stamp // S, stamp % S],
            }
            received = int(reached * S)
            if mark_times is not None:  # the marks' own times, s
                received = int(mark_times[k] * S)
            if late_marks == 'timed' or mark_times is not None:
                event['time'] = [received // S, received % S]
            if late_marks:
                received = int((end - 0.05) * S) + k
            msgs.append((ed.EVENT, received, _string(json.dumps(event))))
        if nerf:
            t = int(reached * S) + 5_000_000
            msgs += _ring(t, [200 + 10 * k + view for view in range(NERF_VIEWS)], 'nerf_view')
    for topic, t, data in sorted(msgs, key=lambda m: m[1]):
        assert w.put(topic, t, data)
    assert w.stop().complete
    return str(path)


def test_expert_bag_gives_the_sent_keyframes_as_targets(tmp_path):
    ep = ed.load_episode(write_bag(tmp_path))
    frame_t = [0.1 * i for i in range(len(ep.frames))]
    marked = [i for i, f in enumerate(ep.frames) if f.keyframe_mark]
    # The first camera frame received at or after each mark; the episode ends at the last one.
    assert marked == [int(np.ceil(r * 10 - 1e-6)) for _, r, *_ in KEYFRAMES]
    assert len(ep.frames) == marked[-1] + 1 and frame_t[marked[-1]] >= KEYFRAMES[-1][1]
    assert ep.instruction == 'slide the block to green target'
    for f, (_, _, position, grip_open, _) in zip(marked, KEYFRAMES):
        assert np.allclose(ep.frames[f].tcp_position, position)
        assert np.allclose(abs(np.dot(ep.frames[f].tcp_quaternion, DOWN)), 1.0)
        # The command, not drive_joint (0.3 rad: held object, would read "open").
        assert ep.frames[f].gripper_joint == (0.0 if grip_open else ed.GRIPPER_CLOSED)
        assert ep.frames[f].finger_positions[0] == pytest.approx(0.0 if grip_open else 0.3)
    # ignore_collisions of a frame = that of the keyframe the arm is moving to.
    ic = [f.ignore_collisions for f in ep.frames]
    assert ic[: marked[0] + 1] == [True] * (marked[0] + 1)
    assert ic[marked[0] + 1 : marked[1] + 1] == [False] * (marked[1] - marked[0])
    assert ic[marked[1] + 1 :] == [True] * (marked[2] - marked[1])
    # Other frames: TCP by forward kinematics of the joint state received before them.
    q, _, _ = joint_trajectory(0.5)
    assert np.allclose(ep.frames[5].tcp_position, ArmKinematics().fk(q)[:3, 3], atol=1e-9)
    assert np.allclose(ep.frames[5].joint_positions, q)
    # Field targets at each keyframe: the input view + the ring views, poses from the bag.
    for k, f in enumerate(marked):
        views = ep.frames[f].target_views
        assert len(views) == 1 + NERF_VIEWS
        assert views[1].rgb[0, 0, 0] == 200 + 10 * k and views[2].rgb[0, 0, 0] == 201 + 10 * k
        assert np.allclose(views[2].T_base_optical[:3, 3], [1.5, 0.7, 0.5])
        assert np.allclose(views[1].K, np.reshape(K, (3, 3)))
        assert np.allclose(views[0].depth, 0.7)
    assert all(f.target_views is None for i, f in enumerate(ep.frames) if i not in marked)
    cam = ep.frames[0].views[0]
    assert np.allclose(cam.T_base_optical[:3, 3], [0.5, 0.0, 0.8])


def test_observation_sets_are_the_targets_of_their_own_camera_frames(tmp_path):
    bag = write_bag(tmp_path, observation_every=5)
    ep = ed.load_episode(bag)
    marked = [i for i, f in enumerate(ep.frames) if f.keyframe_mark]
    for i, f in enumerate(ep.frames):
        if i in marked:  # a mark's frame keeps its keyframe set, even on an observation frame
            k = marked.index(i)
            assert f.target_views[1].rgb[0, 0, 0] == 200 + 10 * k
        elif i % 5 == 0:  # the set with this frame's stamp: its own moment
            assert len(f.target_views) == 1 + NERF_VIEWS
            assert [v.rgb[0, 0, 0] for v in f.target_views[1:]] == [100 + i // 5] * NERF_VIEWS
            assert f.target_views[0].rgb[0, 0, 0] == 10 + i  # the input view of that frame
        else:
            assert f.target_views is None
    # The cache's chains start at the observation sets' frames; each sample's target views are
    # those of the frame its voxels come from (data.field_views: observation, the default).
    cfg = GNFactorConfig.from_yaml('tiny')
    ep = ed.load_episode(bag, cfg.data)
    starts = [i for i in range(0, marked[-1], 5) if i not in marked]  # (frame 0 has a set)
    assert all(ep.frames[i].views for i in starts)
    cache = ed.build_cache_from_bags(bag, tmp_path / 'cache', cfg, progress=False)
    samples = SampleCache(str(tmp_path / 'cache'), cfg, perception_voxelizer(cfg))
    obs_shades = {10 + i for i in starts} | {10 + i for i in marked}
    for j in range(cache['samples']):
        rgb = samples[j].target_rgb
        assert rgb[0, 0, 0, 0] in obs_shades and len(rgb) == 1 + NERF_VIEWS
    # Chains: one per start, through every keyframe after it.
    assert cache['samples'] == sum(sum(1 for m in marked if m > i) for i in starts)


def test_teleop_marks_use_forward_kinematics_and_no_marks_use_every_frame(tmp_path):
    teleop = ed.load_episode(write_bag(tmp_path / 'a', expert=False, nerf=False))
    marked = [i for i, f in enumerate(teleop.frames) if f.keyframe_mark]
    assert len(marked) == 3
    kin = ArmKinematics()
    for f in marked:
        fr = teleop.frames[f]
        assert np.allclose(fr.tcp_position, kin.fk(fr.joint_positions)[:3, 3])
        assert fr.target_views is None
    assert teleop.frames[marked[1]].gripper_joint == pytest.approx(0.3)  # measured
    plain = ed.load_episode(write_bag(tmp_path / 'b', expert=False, marks=False, nerf=False))
    assert not any(f.keyframe_mark for f in plain.frames)
    assert len(plain.frames) == int((KEYFRAMES[-1][1] + 0.3) * 10)


def test_an_xarm7_bag_gives_its_seven_arm_joints(tmp_path):
    """The arm joints are the bag's names before drive_joint: joint1..joint7 for an xArm7."""
    joints = [f'joint{i}' for i in range(1, 8)]
    bag = write_bag(tmp_path, expert=False, nerf=False, arm_joints=joints)

    class Kinematics:  # stands in for an xArm7 model: the TCP at (q1, q7, 0)
        def fk(self, q):
            assert len(q) == 7
            T = np.eye(4)
            T[:3, 3] = [q[0], q[6], 0.0]
            return T

    ep = ed.load_episode(bag, kinematics=Kinematics())
    q, _, _ = joint_trajectory(0.5)
    assert np.allclose(ep.frames[5].joint_positions, [*q, 0.7])
    assert np.allclose(ep.frames[5].tcp_position, [q[0], 0.7, 0.0])
    # Given arm_joints win; the default (xArm6) kinematics refuse joint7 rather than drop it.
    assert len(ed.load_episode(bag, arm_joints=ed.ARM_JOINTS).frames[5].joint_positions) == 6
    with pytest.raises(ValueError, match='joint7'):
        ed.load_episode(bag)
    gripper = ['drive_joint', 'left_finger_joint']
    assert ed.arm_joint_names([['drive_joint'], joints + gripper]) == tuple(joints)
    assert ed.arm_joint_names([['a', 'b']]) == ed.ARM_JOINTS


def test_marks_received_late_stay_at_their_own_time(tmp_path):
    on_time = ed.load_episode(write_bag(tmp_path / 'a'))
    late = ed.load_episode(write_bag(tmp_path / 'b', late_marks='timed'))

    def marked(ep):
        return [i for i, f in enumerate(ep.frames) if f.keyframe_mark]

    assert marked(late) == marked(on_time) and len(marked(late)) == len(KEYFRAMES)
    assert [f.tcp_position.tolist() for f in late.frames] == [
        f.tcp_position.tolist() for f in on_time.frames
    ]
    # Without the event's time the marks fall on the last frame together (what collect's test
    # saw under load before events carried their time).
    untimed = ed.load_episode(write_bag(tmp_path / 'c', late_marks='untimed'))
    assert len(marked(untimed)) == 1
    assert [t for t, _ in eb.keyframe_marks(write_bag(tmp_path / 'd', late_marks='timed'))] == [
        int(reached * S) for _, reached, *_ in KEYFRAMES
    ]


def test_two_marks_within_one_camera_frame_stay_two_keyframes(tmp_path):
    # Keyframes 1 and 2 marked 20 ms apart: the first frame at or after both is the same one.
    ep = ed.load_episode(write_bag(tmp_path, mark_times=[0.9, 1.61, 1.63]))
    marked = [i for i, f in enumerate(ep.frames) if f.keyframe_mark]
    assert len(marked) == 3 and marked[2] == marked[1] + 1, marked


def test_training_and_act_give_a_held_object_the_same_gripper_state(tmp_path):
    """A grasp: the fingers stop on the object at 0.3 rad (below the 0.425 threshold).

    The cached samples' proprio and act's (EpisodeLoop -> proprio_from_drive_joint, with the
    keyframes' commands as the motion node reports them SUCCEEDED) agree on every observation.
    """
    from gnfactor_policy.policy_runner import EpisodeLoop, proprio_from_drive_joint

    cfg = GNFactorConfig.from_yaml('tiny')
    cache = ed.prepare_training_data(str(write_bag(tmp_path / 'bags')), tmp_path / 'run', cfg)
    shard = next(p for p in Path(cache).iterdir() if p.is_dir())
    rows = json.loads((shard / 'samples.json').read_text())['samples']
    s = 1_000_000_000
    checked = 0
    for row in rows:
        loop = EpisodeLoop(budget=8, max_joint_state_age_ns=s, status_timeout_ns=10 * s)
        loop.start('slide the block to green target', 0)
        for k in range(row['kf']):  # the keyframes before this sample's target, all reached
            loop.on_observation(object(), (k + 1) * s)
            loop.on_joint_state(row['proprio'][1], (k + 1) * s)
            job = loop.take_job((k + 1) * s)
            assert loop.issued(job, (k + 1, 0), (k + 1) * s, KEYFRAMES[k][3])
            loop.on_status((k + 1, 0), 4, (k + 1) * s + 1)  # SUCCEEDED
        loop.on_observation(object(), 9 * s)
        loop.on_joint_state(row['proprio'][1], 9 * s)
        job = loop.take_job(9 * s)
        act = proprio_from_drive_joint(job.drive_joint, job.keyframe_index, cfg, job.commanded_open)
        assert act[0] == row['proprio'][0], (row, act)
        checked += row['proprio'][1] > 0.2 and row['proprio'][0] == 0.0  # holding, and closed
    assert checked > 0, 'no observation with the object in the hand'
    # Without the command, drive_joint alone calls the held object's gripper open.
    assert proprio_from_drive_joint(0.3, 1, cfg)[0] == 1.0
    assert proprio_from_drive_joint(0.3, 1, cfg, commanded_open=False)[0] == 0.0


def test_bags_become_cached_samples(tmp_path):
    cfg = GNFactorConfig.from_yaml('tiny')
    bags = tmp_path / 'bags'
    for _ in range(2):
        write_bag(bags, observation_every=5)
    # Only the frames the cache reads have images decoded.
    ep = ed.load_episode(ed.bag_paths(bags)[0], cfg.data)
    with_views = [i for i, f in enumerate(ep.frames) if f.views]
    assert 0 < len(with_views) < len(ep.frames)
    cache = ed.prepare_training_data(bags, tmp_path / 'run', cfg, workers=2)
    assert cache == str(tmp_path / 'run' / 'sample_cache')
    samples = SampleCache(cache, cfg, perception_voxelizer(cfg))
    assert samples.instructions() == ['slide the block to green target']
    n = cfg.model.grid_size
    targets = set()
    for i in range(len(samples)):
        s = samples[i]
        assert s.voxels.shape == (10, n, n, n) and s.voxels[9].sum() > 0
        assert np.all((s.target.trans_index >= 0) & (s.target.trans_index < n))
        assert s.target_rgb.shape[0] == 1 + NERF_VIEWS
        targets.add(tuple(s.target.trans_index))
    want = {
        tuple(position_to_index(np.array(p), cfg.model.scene_bounds, n))
        for _, _, p, _, _ in KEYFRAMES
    }
    assert targets == want
    # A cache is used as it is; resuming the build from the bags is a no-op.
    assert ed.prepare_training_data(cache, tmp_path / 'x', cfg) == cache
    assert ed.build_cache_from_bags(bags, cache, cfg, progress=False)['samples'] == len(samples)
    # Several sources are joined in order, into the same (resumed) cache.
    more = tmp_path / 'more'
    write_bag(more, observation_every=5)
    joined = ed.prepare_training_data([str(bags), str(more)], tmp_path / 'run', cfg)
    assert joined == cache
    manifest = json.loads((Path(cache) / 'manifest.json').read_text())
    assert len(manifest['shards']) == 3 and manifest['samples'] == len(samples) * 3 // 2
    assert [str(p) for p in ed.bag_paths([bags, more])] == [
        str(p) for p in ed.bag_paths(bags) + ed.bag_paths(more)
    ]
    assert ed.prepare_training_data([cache], tmp_path / 'y', cfg) == cache
    with pytest.raises(ed.EpisodeDataError, match='a sample cache'):
        ed.prepare_training_data([cache, str(more)], tmp_path / 'z', cfg)


def test_bad_bags_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ed.EpisodeDataError, match='failed episode'):
        ed.load_episode(write_bag(tmp_path / 'a', metadata={'success': False}))
    with pytest.raises(ed.EpisodeDataError, match='camera_calibration.extrinsics is missing'):
        ed.load_episode(write_bag(tmp_path / 'b', metadata={'camera_calibration': {}}))
    with pytest.raises(ed.EpisodeDataError, match='no episode bags'):
        ed.bag_paths(tmp_path / 'empty')
    good = write_bag(tmp_path / 'c')
    (tmp_path / 'c' / 'index.json').write_text(
        json.dumps({'episodes': [{'path': good.rsplit('/', 1)[1], 'success': True}]})
    )
    assert [str(p) for p in ed.bag_paths(tmp_path / 'c')] == [good]
    assert ed.is_episode_source(tmp_path / 'c') and not ed.is_episode_source(tmp_path / 'empty')


def test_nerf_sets_pair_with_their_marks_even_when_received_before_them():
    """Keyframe 1's views, received before keyframe 1's event, still pair with keyframe 1.

    The recorder received keyframe 1's views before keyframe 1's event (a loaded machine: the sim
    renders on the event and the views overtake it). By receive time both sets would go to mark 0
    and mark 1 would have none; the sim renders one set per event, in order.
    """
    from types import SimpleNamespace

    from gnfactor_policy.episode_dataset import _assign_nerf_sets, _NerfSet

    def nerf_set(t_ns):
        return _NerfSet(t_ns, poses=[np.eye(4)] * 3, infos=[None] * 3)

    marks = [(1_000, {'index': 0}), (2_000, {'index': 1})]
    sets = {5_000_000: nerf_set(1_100), 9_000_000: nerf_set(1_900)}  # stamp -> set; 2nd early
    scan = SimpleNamespace(marks=marks, nerf=sets)
    assert _assign_nerf_sets(scan, [10, 20], np.zeros(0), Path('bag')) == {
        10: 5_000_000,
        20: 9_000_000,
    }
    # An extra set (a /sim/nerf_views/request) breaks the count: receive times decide, and a
    # mark left without a set means none are used.
    sets[12_000_000] = nerf_set(1_950)
    assert _assign_nerf_sets(scan, [10, 20], np.zeros(0), Path('bag')) == {}
    sets[13_000_000] = nerf_set(2_100)
    assert _assign_nerf_sets(scan, [10, 20], np.zeros(0), Path('bag')) == {
        10: 5_000_000,
        20: 13_000_000,
    }


def test_the_card_source_of_a_collect_run_says_whether_its_layouts_had_a_distractor_pool(
    tmp_path,
):
    from gnfactor_episodes.collection_index import (
        CollectionIndex,
        IndexEntry,
        write_collection_index,
    )

    for name, pool, counterpart in (
        ('own', [], False),
        ('pooled', ['gray', 'azure'], False),
        ('counterpart', ['gray', 'azure'], True),
    ):
        root = tmp_path / name
        (root / 'episode_000000').mkdir(parents=True)
        index = CollectionIndex(task='push_buttons', variations=[1], requested=1)
        index.distractor_pool, index.counterpart = pool, counterpart
        index.add(IndexEntry(index=0, task='push_buttons', variation=1, path='episode_000000'))
        write_collection_index(root, index)
        [(source, bags)] = ed.describe_sources(root)
        assert source.kind == 'collect' and bags == [str((root / 'episode_000000').absolute())]
        assert source.details.get('distractor_pool') == (pool or None)
        assert source.details.get('counterpart') == (counterpart or None)


def test_a_rebuilt_cache_finds_its_shards_by_the_bag_fingerprint_without_decoding(
    tmp_path, monkeypatch
):
    bag = write_bag(tmp_path / 'a', observation_every=5)
    cfg = GNFactorConfig.from_yaml('tiny')
    cache = tmp_path / 'cache'
    first = ed.build_cache_from_bags(bag, cache, cfg, progress=False)
    (shard,) = [cache / s['name'] for s in first['shards']]
    fingerprint = eb.bag_fingerprint(bag)
    assert len(fingerprint) == 16
    assert json.loads((shard / 'DONE').read_text())['source'] == fingerprint

    decoded = []
    load = ed.load_episode

    def counting_load(*args, **kwargs):
        decoded.append(args[0])
        return load(*args, **kwargs)

    monkeypatch.setattr(ed, 'load_episode', counting_load)
    assert ed.build_cache_from_bags(bag, cache, cfg, progress=False) == first
    assert decoded == []  # the fingerprint alone found the shard
    # A shard from before fingerprints: found by decoding once, then by its fingerprint.
    done = json.loads((shard / 'DONE').read_text())
    del done['source']
    (shard / 'DONE').write_text(json.dumps(done))
    assert ed.build_cache_from_bags(bag, cache, cfg, progress=False) == first
    assert len(decoded) == 1
    assert json.loads((shard / 'DONE').read_text())['source'] == fingerprint
    assert ed.build_cache_from_bags(bag, cache, cfg, progress=False) == first
    assert len(decoded) == 1
    # Another field-target choice never reuses the shard, fingerprint or not.
    keyframe_cfg = GNFactorConfig.from_yaml('tiny')
    keyframe_cfg.data.field_views = 'keyframe'
    ed.build_cache_from_bags(bag, cache, keyframe_cfg, progress=False)
    assert len(decoded) == 2
    # The fingerprint changes with the bag's content, and is '' for a bag not closed.
    meta = Path(bag) / 'metadata.yaml'
    meta.write_text(meta.read_text() + '# rewritten\n')
    assert eb.bag_fingerprint(bag) not in ('', fingerprint)
    meta.unlink()
    assert eb.bag_fingerprint(bag) == ''
