"""Recorded episodes (rosbag2 MCAP bags of the recorder) -> in-memory :class:`data.Episode`.

No ROS: bags are read with ``gnfactor_episodes.episode_bag`` (rosbags). One :class:`Frame` per
input camera frame (colour paired with aligned depth by stamp, as the voxelizer pairs them),
with the joint state received last before it. Times are the recorder's receive times (one
clock for every topic: sim time when the graph ran on /clock).

Keyframes, in order of preference:
- expert bags (keyframes sent on /gnfactor/keyframe/pose + /gripper, marks on
  /gnfactor/episode/event when each SUCCEEDED): the frame at keyframe i's mark is marked and its
  target is the pose sent (link_tcp in link_base) with its gripper_open and ignore_collisions;
  the observation of keyframe i is the frame at mark i - 1 (the robot at rest just before
  keyframe i was sent; for i = 0 the episode start). Frames after the last mark are dropped.
- marks without keyframe topics (teleop): the marked frames, TCP pose by forward kinematics of
  their joint states, the measured gripper state;
- no marks: every frame, and ``data.extract_keyframes``' heuristic decides.

Neural-field targets (ring views on /sim/nerf_views/*, two kinds told apart by their frame_id):
a keyframe set (`nerf_view_<k>`, rendered after each mark, matched to the marks by order or time)
belongs to the mark's frame; an observation set (`nerf_obs_view_<k>`, rendered with every N-th
camera frame, collect --nerf-every) to the camera frame with the same header stamp. A frame's
set plus its input view are its target views; data.py picks the frames' by data.field_views
(observation or keyframe) and uses the input views where a frame has no set. Units: metres,
radians, quaternions xyzw, link_base.

Arm joints: those the bag's /joint_states names before drive_joint (joint1..joint6 for an
xArm6, joint1..joint7 for an xArm7, as the driver and the sim publish them), or the
``arm_joints`` given to :func:`load_episode`; joint1..joint6 when the bag names no drive_joint.
"""

from __future__ import annotations

import json
import logging
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, List, Optional, Sequence, Union

import numpy as np
from scipy.spatial.transform import Rotation

import gnfactor_episodes.topics as episode_topics
from gnfactor_common.contract import XARM6_JOINTS
from gnfactor_common.geometry import pose_matrix
from gnfactor_episodes.collection_index import (
    CollectionIndexError,
    index_file,
    read_collection_index,
)
from gnfactor_episodes.events import event_time_ns, parse_keyframe_event

from .card import DataSource
from .config import DataConfig
from .data import (
    CameraView,
    Episode,
    Frame,
    chain_starts,
    demo_chains,
    extract_keyframes,
    gripper_open_states,
)

log = logging.getLogger(__name__)

COLOR = episode_topics.COLOR_TOPIC
DEPTH = episode_topics.DEPTH_TOPIC
INFO = episode_topics.CAMERA_INFO_TOPIC
JOINTS = episode_topics.JOINT_STATES_TOPIC
KF_POSE = episode_topics.KEYFRAME_POSE_TOPIC
KF_GRIPPER = episode_topics.KEYFRAME_GRIPPER_TOPIC
EVENT = episode_topics.EVENT_TOPIC
INSTRUCTION = episode_topics.INSTRUCTION_TOPIC
NERF = episode_topics.NERF_NS
NERF_TOPICS = {
    episode_topics.NERF_COLOR_TOPIC: 'color',
    episode_topics.NERF_DEPTH_TOPIC: 'depth',
    episode_topics.NERF_CAMERA_INFO_TOPIC: 'info',
    episode_topics.NERF_POSE_TOPIC: 'pose',
}
ARM_JOINTS = XARM6_JOINTS  # the default arm; an xArm7's bags name joint7 too (arm_joints)
GRIPPER_JOINT = 'drive_joint'
GRIPPER_CLOSED = 0.85  # drive_joint radians
PAIR_TOLERANCE_NS = 10_000_000  # colour/depth pairing, as the voxelizer's pair_tolerance


class EpisodeDataError(ValueError):
    """A bag cannot be turned into an episode; the message names the bag and the problem."""


@dataclass
class _KeyframeCommand:
    stamp: int
    position: np.ndarray
    quaternion: np.ndarray
    gripper_open: Optional[bool] = None
    ignore_collisions: Optional[bool] = None


@dataclass
class _NerfSet:
    t_ns: int  # receive time of its first message
    poses: list = field(default_factory=list)
    colors: list = field(default_factory=list)
    depths: list = field(default_factory=list)
    infos: list = field(default_factory=list)
    observation: bool = False  # an observation set (rendered with a camera frame), by frame_id


def _header_stamp(raw: bytes) -> int:
    """Header stamp (ns) of a CDR message that starts with std_msgs/Header, without decoding."""
    sec, nsec = struct.unpack_from('<iI', raw, 4)  # after the 4-byte CDR encapsulation header
    return sec * 1_000_000_000 + nsec


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def arm_joint_names(joint_states: Sequence[Sequence[str]]) -> tuple[str, ...]:
    """Return the arm joints of /joint_states name lists: the names before drive_joint.

    The first list with drive_joint after at least one other name decides (the xArm driver's
    merged /joint_states and the sim's list the arm joints base outwards, then the gripper's);
    ARM_JOINTS (the xArm6's joint1..joint6) when no list has one.
    """
    for names in joint_states:
        names = list(names)
        if GRIPPER_JOINT in names and names.index(GRIPPER_JOINT) > 0:
            return tuple(names[: names.index(GRIPPER_JOINT)])
    return tuple(ARM_JOINTS)


Sources = Union[str, os.PathLike, Sequence[Union[str, os.PathLike]]]


def bag_paths(source: Sources) -> List[Path]:
    """Return the episode bags of a collect index, a directory of bags, or one bag directory.

    The sources: a collect index file, a directory with `index.json`, a directory of bag
    directories, or one bag directory; sorted, kept episodes only for an index. A list of such
    sources gives their bags one source after the other (e.g. clean and noisy demonstrations).

    Raises EpisodeDataError when nothing is found (in any one source of a list).
    """
    if isinstance(source, (list, tuple)):
        if not source:
            raise EpisodeDataError('no episode sources given')
        return [bag for one in source for bag in bag_paths(one)]
    p = Path(source).expanduser()
    index = index_file(p)
    if index.is_file():
        try:
            return read_collection_index(index).bag_paths(index.parent)
        except CollectionIndexError as exc:
            raise EpisodeDataError(str(exc)) from None
    if (p / 'metadata.yaml').is_file():
        return [p]
    bags = sorted(d for d in p.glob('*') if (d / 'metadata.yaml').is_file()) if p.is_dir() else []
    if not bags:
        raise EpisodeDataError(
            f'{p}: no episode bags (directories with metadata.yaml) and no index.json'
        )
    return bags


def _extrinsics(meta: dict, bag: Path) -> np.ndarray:
    from gnfactor_perception.calibration import CalibrationError, extrinsics_matrix

    calib = meta.get('camera_calibration')
    ext = calib.get('extrinsics') if isinstance(calib, dict) else None
    if not isinstance(ext, dict):
        raise EpisodeDataError(
            f'{bag}: metadata camera_calibration.extrinsics is missing (the '
            f'recorder needs camera_calibration_file)'
        )
    if ext.get('parent_frame', 'link_base') != 'link_base':
        raise EpisodeDataError(
            f'{bag}: camera_calibration.extrinsics.parent_frame is '
            f'{ext.get("parent_frame")!r}, must be link_base'
        )
    try:
        return extrinsics_matrix(
            ext.get('translation'),
            ext.get('rotation_xyzw'),
            f'{bag}: camera_calibration.extrinsics',
        )
    except CalibrationError as exc:
        raise EpisodeDataError(str(exc)) from None


def _view(color, depth, info, T: np.ndarray, name: str) -> CameraView:
    from gnfactor_perception.image_conversion import FrameError, camera_frame, camera_intrinsics

    try:
        f = camera_frame(color, depth, camera_intrinsics(info), T, name)
    except (FrameError, ValueError) as exc:
        raise EpisodeDataError(f'{name}: {exc}') from None
    return CameraView(f.rgb, f.depth, f.K, f.T_base_optical)


def _pose_matrix(msg) -> np.ndarray:
    p, o = msg.pose.position, msg.pose.orientation
    return pose_matrix([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])


class _BagScan:
    """Pass 1 over a bag: everything but the image payloads."""

    def __init__(self, bag: Path) -> None:
        from gnfactor_episodes.episode_bag import read_episode
        from gnfactor_perception.sync import StampMatcher

        self.joints: list[tuple[int, dict, dict]] = []  # (t, position by name, velocity)
        self.joint_names: list[list[str]] = []  # each distinct /joint_states name list
        self.frames: list[tuple[int, int, int]] = []  # (t colour, colour stamp, depth stamp)
        self.info = None
        self.marks: list[tuple[int, dict]] = []
        self.commands: dict[int, _KeyframeCommand] = {}
        self.nerf: dict[int, _NerfSet] = {}
        self.instruction = ''
        matcher = StampMatcher(2, PAIR_TOLERANCE_NS, max_queue=16)
        color_t: dict[int, int] = {}
        topics = [COLOR, DEPTH, INFO, JOINTS, KF_POSE, KF_GRIPPER, EVENT, INSTRUCTION, *NERF_TOPICS]
        for m in read_episode(bag, topics):
            if m.topic in (COLOR, DEPTH):
                stamp = _header_stamp(m.raw)
                if m.topic == COLOR:
                    color_t[stamp] = m.t_ns
                pair = matcher.push(0 if m.topic == COLOR else 1, stamp, None)
                if pair is not None:
                    (cs, ds), _ = pair
                    self.frames.append((color_t.pop(cs, m.t_ns), cs, ds))
            elif m.topic == JOINTS:
                msg = m.msg
                names = list(msg.name)
                if not self.joint_names or names != self.joint_names[-1]:
                    self.joint_names.append(names)
                self.joints.append(
                    (
                        m.t_ns,
                        dict(zip(names, np.asarray(msg.position, float))),
                        dict(zip(names, np.asarray(msg.velocity, float)))
                        if len(msg.velocity) == len(names)
                        else {},
                    )
                )
            elif m.topic == INFO and self.info is None:
                self.info = m.msg
            elif m.topic == EVENT:
                event = parse_keyframe_event(m.msg.data)  # None: malformed or another event
                if event is not None:
                    # At the event's own time where it has one: under load the recorder
                    # received all of an episode's marks together, at its end.
                    t = event_time_ns(event)
                    self.marks.append((m.t_ns if t is None else t, event))
            elif m.topic == KF_POSE:
                stamp = _stamp_ns(m.msg.header.stamp)
                T = _pose_matrix(m.msg)
                cmd = self.commands.setdefault(stamp, _KeyframeCommand(stamp, None, None))
                cmd.position, cmd.quaternion = T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()
            elif m.topic == KF_GRIPPER:
                msg = m.msg
                values = dict(zip(msg.name, msg.position))
                cmd = self.commands.setdefault(
                    _stamp_ns(msg.header.stamp),
                    _KeyframeCommand(_stamp_ns(msg.header.stamp), None, None),
                )
                cmd.gripper_open = bool(values.get('gripper_open', 1.0) >= 0.5)
                cmd.ignore_collisions = bool(values.get('ignore_collisions', 0.0) >= 0.5)
            elif m.topic == INSTRUCTION:
                self.instruction = m.msg.data
            elif m.topic in NERF_TOPICS:
                stamp = _header_stamp(m.raw)
                s = self.nerf.setdefault(stamp, _NerfSet(m.t_ns))
                kind = NERF_TOPICS[m.topic]
                if kind == 'pose':
                    s.poses.append(_pose_matrix(m.msg))
                elif kind == 'info':
                    s.infos.append(m.msg)
                    if m.msg.header.frame_id.startswith(episode_topics.OBSERVATION_SET_PREFIX):
                        s.observation = True
        self.marks.sort(key=lambda x: x[0])


def _load_images(bag: Path, wanted: set[int], nerf_wanted: set[int]) -> tuple[dict, dict, dict]:
    """Pass 2: the colour/depth messages of the wanted stamps, the wanted NeRF sets' images."""
    from gnfactor_episodes.episode_bag import read_episode

    colors: dict[int, Any] = {}
    depths: dict[int, Any] = {}
    nerf: dict[int, dict[str, list]] = {}
    topics = [COLOR, DEPTH] + (
        [episode_topics.NERF_COLOR_TOPIC, episode_topics.NERF_DEPTH_TOPIC] if nerf_wanted else []
    )
    for m in read_episode(bag, topics):
        stamp = _header_stamp(m.raw)
        if m.topic == COLOR and stamp in wanted:
            colors[stamp] = m.msg
        elif m.topic == DEPTH and stamp in wanted:
            depths[stamp] = m.msg
        elif m.topic.startswith(NERF) and stamp in nerf_wanted:
            # (The input camera can share a stamp with a ring set: match by topic, not stamp.)
            nerf.setdefault(stamp, {'color': [], 'depth': []})[
                'color' if m.topic.endswith('color') else 'depth'
            ].append(m.msg)
    return colors, depths, nerf


def load_episode(
    bag_path: str | os.PathLike,
    data_cfg: Optional[DataConfig] = None,
    kinematics=None,
    require_success: bool = True,
    arm_joints: Optional[Sequence[str]] = None,
) -> Episode:
    """Read one recorded bag as an :class:`Episode` (see the module docstring).

    With ``data_cfg`` only the frames the cache builder reads (observation frames of the demo
    chains and keyframes) get their images decoded (memory: a 640x480 teleop bag is GBs raw).
    ``kinematics``: an object with ``fk(q) -> 4x4`` (link_tcp in link_base) for the TCP pose of
    frames; default ``xarm_motion.kinematics.ArmKinematics`` of the shipped xArm6 URDF with the
    arm joints. ``arm_joints``: the joint names of ``Frame.joint_positions``, base outwards;
    default the bag's (:func:`arm_joint_names`). Raises EpisodeDataError for an unclosed,
    incomplete or failed (``success`` false) bag, or one without camera frames.
    """
    from gnfactor_episodes.episode_bag import (
        BagNotClosedError,
        EpisodeError,
        bag_fingerprint,
        read_episode_metadata,
    )

    bag = Path(bag_path)
    try:
        meta = read_episode_metadata(bag)
    except (BagNotClosedError, EpisodeError, OSError) as exc:
        raise EpisodeDataError(f'{bag}: {exc}') from None
    if meta.get('complete') is False:
        raise EpisodeDataError(f'{bag}: incomplete episode ({meta.get("reason", "")})')
    if require_success and meta.get('success') is False:
        raise EpisodeDataError(f'{bag}: a failed episode (success false) is no demonstration')
    T_cam = _extrinsics(meta, bag)
    scan = _BagScan(bag)
    if not scan.frames:
        raise EpisodeDataError(f'{bag}: no paired colour/depth frames on {COLOR} and {DEPTH}')
    if scan.info is None:
        raise EpisodeDataError(f'{bag}: no {INFO} message')
    frame_t = np.array([t for t, _, _ in scan.frames], dtype=np.int64)
    n = len(frame_t)

    # The joint state received last before each frame (or the first one).
    if not scan.joints:
        raise EpisodeDataError(f'{bag}: no {JOINTS} messages')
    joint_t = np.array([t for t, _, _ in scan.joints], dtype=np.int64)
    ji = np.clip(np.searchsorted(joint_t, frame_t, side='right') - 1, 0, len(joint_t) - 1)
    arm = tuple(arm_joints) if arm_joints is not None else arm_joint_names(scan.joint_names)
    try:
        q = np.array([[scan.joints[j][1][name] for name in arm] for j in ji])
        drive = np.array([scan.joints[j][1].get(GRIPPER_JOINT, 0.0) for j in ji])
    except KeyError as exc:
        raise EpisodeDataError(f'{bag}: {JOINTS} lacks joint {exc}') from None
    v = np.array([[scan.joints[j][2].get(name, 0.0) for name in arm] for j in ji])

    # Marks -> frames (the first frame received at or after the mark).
    mark_frames = [min(int(np.searchsorted(frame_t, t, side='left')), n - 1) for t, _ in scan.marks]
    # Two marks on one frame would merge two keyframes (under load the camera can skip a frame
    # between two quick keyframes): each later mark takes the frame after the previous one.
    for i in range(1, len(mark_frames)):
        mark_frames[i] = min(max(mark_frames[i], mark_frames[i - 1] + 1), n - 1)
    commands = [
        c for c in scan.commands.values() if c.quaternion is not None and c.gripper_open is not None
    ]
    by_stamp = {c.stamp: c for c in commands}
    kf_cmd: list[Optional[_KeyframeCommand]] = []
    for _, event in scan.marks:
        stamp = event.get('stamp')
        cmd = (
            by_stamp.get(int(stamp[0]) * 1_000_000_000 + int(stamp[1]))
            if isinstance(stamp, list) and len(stamp) == 2
            else None
        )
        kf_cmd.append(cmd)
    expert = bool(scan.marks) and all(c is not None for c in kf_cmd)
    if scan.marks:
        n = mark_frames[-1] + 1  # the episode ends at its last keyframe

    if kinematics is None:
        from xarm_motion.kinematics import ArmKinematics

        kinematics = ArmKinematics(arm_joints=arm)
    poses = [kinematics.fk(q[i]) for i in range(n)]
    tcp_p = [T[:3, 3] for T in poses]
    tcp_q = [Rotation.from_matrix(T[:3, :3]).as_quat() for T in poses]
    gripper = drive[:n].copy()
    ignore = np.zeros(n, dtype=bool)
    marked = np.zeros(n, dtype=bool)
    for f in mark_frames:
        marked[f] = True
    if expert:
        # Targets are the commands; the gripper state is the command once the keyframe is done
        # (a closed gripper stopped by the object it holds reads "open" by drive_joint).
        # Frames after mark i - 1 up to mark i moved towards keyframe i: its ignore_collisions.
        start = 0
        for f, cmd in zip(mark_frames, kf_cmd):
            tcp_p[f], tcp_q[f] = np.asarray(cmd.position), np.asarray(cmd.quaternion)
            ignore[start : f + 1] = cmd.ignore_collisions
            gripper[f:] = 0.0 if cmd.gripper_open else GRIPPER_CLOSED
            start = f + 1

    # Ring views: keyframe sets to the marks' frames, observation sets to their camera frames.
    nerf_for_frame = {
        **_observation_sets(scan, n),
        **(_assign_nerf_sets(scan, mark_frames, frame_t, bag) if scan.marks else {}),
    }
    # Which frames need images: all, or what the cache builder will read.
    if data_cfg is not None:
        open_state = gripper_open_states(gripper, data_cfg.gripper_open_threshold)
        kfs = extract_keyframes(
            v[:n],
            open_state,
            marked if marked.any() else None,
            data_cfg.keyframe_velocity_threshold,
            data_cfg.keyframe_cooldown,
        )
        every = data_cfg.demo_augmentation_every
        observation = data_cfg.field_views == 'observation'
        starts = chain_starts(kfs, every, nerf_for_frame if observation else ())
        needed = {c[0] for c in demo_chains(n, kfs, every, starts)} | set(kfs)
    else:
        needed = set(range(n))

    nerf_needed = {s for f, s in nerf_for_frame.items() if f in needed}
    colors, depths, nerf_images = _load_images(
        bag, {scan.frames[i][1] for i in needed} | {scan.frames[i][2] for i in needed}, nerf_needed
    )
    frames: List[Frame] = []
    for i in range(n):
        views: List[CameraView] = []
        target_views = None
        if i in needed:
            _, cs, ds = scan.frames[i]
            views = [_view(colors[cs], depths[ds], scan.info, T_cam, f'{bag.name} frame {i}')]
            s = nerf_for_frame.get(i)
            if s is not None:
                ns, imgs = scan.nerf[s], nerf_images[s]
                target_views = views + [
                    _view(c, d, info, T, f'{bag.name} NeRF view {k} at frame {i}')
                    for k, (c, d, info, T) in enumerate(
                        zip(imgs['color'], imgs['depth'], ns.infos, ns.poses)
                    )
                ]
        frames.append(
            Frame(
                joint_positions=q[i],
                joint_velocities=v[i],
                gripper_joint=float(gripper[i]),
                finger_positions=np.array([drive[i], drive[i]]),
                tcp_position=np.asarray(tcp_p[i]),
                tcp_quaternion=np.asarray(tcp_q[i]),
                views=views,
                target_views=target_views,
                keyframe_mark=bool(marked[i]),
                ignore_collisions=bool(ignore[i]),
            )
        )
    instruction = meta.get('instruction') or scan.instruction
    if not instruction:
        raise EpisodeDataError(f'{bag}: no instruction (metadata or {INSTRUCTION})')
    info = {k: meta[k] for k in ('task', 'variation', 'seed') if meta.get(k) not in (None, '')}
    info['bag'] = str(bag.absolute())
    return Episode(
        instruction=str(instruction),
        frames=frames,
        name=bag.name,
        info=info,
        source_id=bag_fingerprint(bag),
    )


def _observation_sets(scan: _BagScan, n: int) -> dict[int, int]:
    """Return {frame: observation set stamp} for the first n camera frames.

    Each complete observation set goes to the camera frame whose colour image has its header
    stamp (the sim renders both in one tick).
    """
    by_stamp = {cs: i for i, (_, cs, _) in enumerate(scan.frames[:n])}
    sizes = {len(s.poses) for s in scan.nerf.values() if s.observation}
    out = {}
    for stamp, s in scan.nerf.items():
        if s.observation and s.poses and len(s.poses) == len(s.infos) == max(sizes):
            if stamp in by_stamp:
                out[by_stamp[stamp]] = stamp
    return out


def _assign_nerf_sets(
    scan: _BagScan, mark_frames: Sequence[int], frame_t: np.ndarray, bag: Path
) -> dict[int, int]:
    """{mark frame: NeRF set stamp}.

    The sim renders one set per keyframe event, in the order the events come, each set under
    one header stamp (its sim time). So when there are as many complete sets as marks, the k-th
    set (by stamp) belongs to the k-th mark. Receive times cannot decide it: the event and the
    views come from different publishers, and under load the recorder can receive a set before
    the event that caused it. With any other count (extra /sim/nerf_views/request sets), each
    set goes to the last mark received before it.

    Only when every mark has a complete set of the same size (data.py stores the same number of
    target views per keyframe); otherwise none are used.
    """
    keyframe_sets = {stamp: s for stamp, s in scan.nerf.items() if not s.observation}
    if not keyframe_sets:
        return {}
    complete = sorted(
        (stamp, s) for stamp, s in keyframe_sets.items() if s.poses and len(s.poses) == len(s.infos)
    )
    out: dict[int, int] = {}
    sizes = {len(s.poses) for _, s in complete}
    if len(complete) == len(scan.marks):
        for frame, (stamp, _) in zip(mark_frames, complete):
            out.setdefault(frame, stamp)
    else:
        mark_t = [t for t, _ in scan.marks]
        for stamp, s in sorted(complete, key=lambda kv: kv[1].t_ns):
            i = int(np.searchsorted(mark_t, s.t_ns, side='right')) - 1
            if i >= 0:
                out.setdefault(mark_frames[i], stamp)
    if len(out) != len(set(mark_frames)) or len(sizes) != 1:
        log.warning(
            '%s: NeRF views for %d of %d keyframes (sizes %s): using the input views as the '
            'field targets',
            bag,
            len(out),
            len(set(mark_frames)),
            sorted(sizes),
        )
        return {}
    return out


class BagEpisode(Episode):
    """An Episode read from its bag on first access to ``frames`` (pickles as the path only).

    build_cache's worker processes then read the bags themselves, in parallel, and the main
    process never holds more than one episode's images.
    """

    def __init__(
        self, bag: str | os.PathLike, data_cfg: Optional[DataConfig] = None, instruction: str = ''
    ) -> None:
        self.bag, self.data_cfg = Path(bag), data_cfg
        self._episode: Optional[Episode] = None
        self.name = self.bag.name
        self._instruction = instruction

    def _load(self) -> Episode:
        if self._episode is None:
            self._episode = load_episode(self.bag, self.data_cfg)
        return self._episode

    @property
    def frames(self) -> List[Frame]:  # type: ignore[override]
        return self._load().frames

    @frames.setter
    def frames(self, value) -> None:
        raise AttributeError('BagEpisode frames come from the bag')

    @property
    def instruction(self) -> str:  # type: ignore[override]
        return self._load().instruction

    @instruction.setter
    def instruction(self, value) -> None:
        raise AttributeError('BagEpisode instruction comes from the bag')

    @property
    def info(self) -> dict:  # type: ignore[override]
        return self._load().info

    @info.setter
    def info(self, value) -> None:
        raise AttributeError('BagEpisode info comes from the bag')

    @property
    def source_id(self) -> str:  # type: ignore[override]
        """The bag's fingerprint, read without loading the episode (see bag_fingerprint)."""
        from gnfactor_episodes.episode_bag import bag_fingerprint

        return bag_fingerprint(self.bag)

    @source_id.setter
    def source_id(self, value) -> None:
        raise AttributeError('BagEpisode source_id comes from the bag')

    def __getstate__(self) -> dict:
        return {
            'bag': self.bag,
            'data_cfg': self.data_cfg,
            '_episode': None,
            'name': self.name,
            '_instruction': self._instruction,
        }


def iter_bag_episodes(
    source: Sources, data_cfg: Optional[DataConfig] = None
) -> Iterator[BagEpisode]:
    """Lazy episodes of every bag of `source` (see :func:`bag_paths`), in order."""
    for bag in bag_paths(source):
        yield BagEpisode(bag, data_cfg)


def is_episode_source(path: Sources) -> bool:
    """Return True if `path` holds recorded episodes (index.json or bags), not a sample cache.

    For a list, True if every one of them does.
    """
    if isinstance(path, (list, tuple)):
        return bool(path) and all(is_episode_source(p) for p in path)
    p = Path(path).expanduser()
    if (p / 'manifest.json').is_file():
        return False
    try:
        return bool(bag_paths(p))
    except EpisodeDataError:
        return False


def describe_sources(data: Sources) -> list[tuple[DataSource, list[str]]]:
    """Describe each training source for the model card: (DataSource, its bag paths).

    A collect index gives kind 'collect' with its run's task, variations, seed, requested,
    replaced, failed, nerf_views, approach_noise, distractor_pool and counterpart (when used);
    bags without
    an index (teleop recordings) kind 'bags'; anything else is a sample cache (kind
    'sample_cache', no bags). Bag paths are absolute, as `Episode.info['bag']`.
    """
    out = []
    for one in data if isinstance(data, (list, tuple)) else [data]:
        p = Path(one).expanduser()
        if not is_episode_source(p):
            out.append((DataSource('sample_cache', str(one)), []))
            continue
        bags = [str(b.absolute()) for b in bag_paths(p)]
        index = index_file(p)
        if index.is_file():
            run = read_collection_index(index)
            details = {
                'task': run.task,
                'variations': list(run.variations),
                'seed': run.seed,
                'requested': run.requested,
                'replaced': run.replaced,
                'failed': len(run.failed),
                'nerf_views': run.nerf_views,
                'approach_noise': run.approach_noise,
                'complete': run.complete,
            }
            if run.distractor_pool:  # the layouts were not the task's own (collect option)
                details['distractor_pool'] = list(run.distractor_pool)
            if run.counterpart:  # each instruction names the layout's pool distractor
                details['counterpart'] = True
            out.append((DataSource('collect', str(one), len(bags), details), bags))
        else:
            out.append((DataSource('bags', str(one), len(bags)), bags))
    return out


def build_cache_from_bags(
    source: Sources,
    out_dir: str | os.PathLike,
    cfg,
    workers: int = 0,
    teacher=None,
    progress: bool = True,
) -> dict:
    """data.build_cache over the episodes of `source` (bags read in the worker processes)."""
    from .data import build_cache

    return build_cache(
        iter_bag_episodes(source, cfg.data),
        str(out_dir),
        cfg,
        workers=workers,
        teacher=teacher,
        progress=progress,
    )


def prepare_training_data(
    data: Sources,
    out_dir: str | os.PathLike,
    cfg,
    workers: int = 0,
    teacher=None,
    rank: int = 0,
    wait_timeout: float = 24 * 3600.0,
) -> str:
    """Return the sample cache to train from.

    `data` itself when it is one, else a cache built (or resumed) from its recorded episodes in
    ``out_dir/sample_cache``. `data` may be a list of episode sources (their bags in order), or a
    list of one sample cache; EpisodeDataError for a list that mixes a sample cache with other
    sources.

    Under DDP only rank 0 builds; the other ranks wait until the cache's manifest lists a shard
    per bag of `data` (shard names are deterministic, so a resumed cache counts too).
    """
    if isinstance(data, (list, tuple)):
        if len(data) == 1:
            data = data[0]
        elif not is_episode_source(data):
            caches = [str(d) for d in data if not is_episode_source(d)]
            raise EpisodeDataError(
                f'{caches}: a sample cache (or no episodes) among several '
                f'training sources; give one sample cache, or only recorded '
                f'episodes'
            )
    if not is_episode_source(data):
        return str(data)
    cache = Path(out_dir) / 'sample_cache'
    if rank == 0:
        build_cache_from_bags(data, cache, cfg, workers=workers, teacher=teacher)
        return str(cache)
    want = len(bag_paths(data))
    deadline = time.monotonic() + wait_timeout
    while True:
        try:
            shards = json.loads((cache / 'manifest.json').read_text())['shards']
            if len(shards) == want and all((cache / s['name'] / 'DONE').is_file() for s in shards):
                return str(cache)
        except (OSError, ValueError, KeyError):
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(
                f'rank {rank}: sample cache {cache} not built within {wait_timeout:.0f} s'
            )
        time.sleep(1.0)
