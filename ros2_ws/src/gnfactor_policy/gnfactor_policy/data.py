"""Training data: keyframes, demo augmentation, SE(3) augmentation, samples and the sample cache.

Episodes are given in memory (:class:`Episode` of :class:`Frame`); the bag reader that makes them
from recorded rosbag2 episodes plugs in front of :func:`build_cache`. The voxel observation is
made by a plugged function ``voxelize(views) -> float32 [10, X, Y, Z]`` (the perception
package's dense voxelizer in practice), so training and deployment share one implementation.

Frames and units: link_base, metres, radians; quaternions xyzw; cameras as
:class:`CameraView` (rgb uint8 HxWx3, depth metres float32 HxW with 0 = none, K 3x3 in the
CameraInfo/OpenCV convention, T_base_optical 4x4 = link_base <- optical frame).
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

from .action import ActionTarget, encode_keyframe, proprio_vector
from .config import DataConfig, GNFactorConfig

log = logging.getLogger(__name__)

# 2 (2026-12-21): target views stored flat with tgt_offsets, grouped per observation or keyframe.
CACHE_VERSION = 2


@dataclass
class CameraView:
    """One RGB-D view with its calibration."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_base_optical: np.ndarray


VoxelizeFn = Callable[[Sequence[CameraView]], np.ndarray]


@dataclass
class Frame:
    """One recorded time step of a demonstration."""

    joint_positions: np.ndarray  # radians
    joint_velocities: np.ndarray  # rad/s
    gripper_joint: float  # drive_joint radians, 0 = open, 0.85 = closed
    finger_positions: np.ndarray  # (2,), the proprio finger values (drive_joint units by default)
    tcp_position: np.ndarray  # (3,) link_tcp in link_base, metres
    tcp_quaternion: np.ndarray  # (4,) xyzw
    views: List[CameraView] = field(default_factory=list)  # input cameras
    target_views: Optional[List[CameraView]] = (
        None  # neural-field targets (default: the input views)
    )
    keyframe_mark: bool = False  # explicit mark (teleop button / expert)
    ignore_collisions: bool = False


@dataclass
class Episode:
    """A demonstration: an instruction and its frames."""

    instruction: str
    frames: List[Frame]
    name: str = ''
    # Where it came from, for the model card: task, variation, seed (layout), bag (its path).
    info: dict = field(default_factory=dict)
    # A fingerprint of the recording it was read from ('' for none): a cache build that finds a
    # shard with the same one reuses it without decoding the episode (see _write_shard).
    source_id: str = ''


@dataclass
class Sample:
    """One training sample (after augmentation when enabled)."""

    voxels: np.ndarray  # float32 [10, X, Y, Z]
    instruction: str
    proprio: np.ndarray  # float32 (4,)
    target: ActionTarget
    position: np.ndarray  # continuous keyframe position (m, link_base)
    quaternion: np.ndarray  # xyzw
    target_rgb: np.ndarray  # uint8 [V, h, w, 3]
    target_depth: np.ndarray  # float32 [V, h, w] metres (0 = none)
    target_K: np.ndarray  # float32 [V, 3, 3]
    target_T: np.ndarray  # float64 [V, 4, 4] link_base <- optical
    target_feat: Optional[np.ndarray] = None  # float16 [V, C, h, w] teacher features


# ----------------------------------------------------------------------------- keyframes


def gripper_open_states(gripper_joint: np.ndarray, threshold: float = 0.425) -> np.ndarray:
    """Open (True) where drive_joint < threshold radians."""
    return np.asarray(gripper_joint, dtype=np.float64) < threshold


def proprio_gripper_open(
    drive_joint: float, commanded_open: Optional[bool], threshold: float = 0.425
) -> bool:
    """Return the proprio's gripper state; the one definition of training and of `act`.

    The gripper command of the last keyframe reached, when there is one: a gripper closed on an
    object stops at about 0.3 rad, which the drive_joint threshold would call open. Before any
    keyframe command (an episode's start, a teleop bag without commands) it is
    drive_joint < threshold (rad). The sample cache gets it from `Frame.gripper_joint`, which
    episode_dataset sets to the command from each keyframe on; act from the last SUCCEEDED
    keyframe it sent.
    """
    if commanded_open is not None:
        return bool(commanded_open)
    return bool(gripper_open_states(np.array([drive_joint]), threshold)[0])


def extract_keyframes(
    joint_velocities: np.ndarray,
    gripper_open: np.ndarray,
    marks: Optional[np.ndarray] = None,
    velocity_threshold: float = 0.1,
    cooldown: int = 4,
) -> List[int]:
    """Keyframe frame indices of one episode.

    With explicit marks (any True in ``marks``): the marked frames plus the last frame. Otherwise
    the PerAct/GNFactor heuristic: i > 0 where the gripper state changes, or where the arm has
    stopped (all |joint velocity| < threshold, gripper unchanged over i-2..i+1, not the
    second-to-last frame, at least ``cooldown`` frames after the previous stop), and the last
    frame; of two adjacent final keyframes the earlier is dropped.
    """
    vel = np.asarray(joint_velocities, dtype=np.float64)
    grip = np.asarray(gripper_open, dtype=bool)
    n = len(grip)
    if vel.shape[0] != n:
        raise ValueError(f'joint_velocities has {vel.shape[0]} frames but gripper_open has {n}')
    if n == 0:
        return []
    if marks is not None and np.any(marks):
        kf = sorted(set(np.flatnonzero(np.asarray(marks, dtype=bool)).tolist()) | {n - 1})
        return kf
    keyframes: List[int] = []
    buffer = 0
    for i in range(n):
        if i == 0:
            continue
        changed = grip[i] != grip[i - 1]
        last = i == n - 1
        stopped = False
        if buffer <= 0 and i < n - 2:
            small = bool(np.all(np.abs(vel[i]) < velocity_threshold))
            lo, hi = max(0, i - 2), min(n, i + 2)
            steady = bool(np.all(grip[lo:hi] == grip[i]))
            stopped = small and steady
        buffer = cooldown if stopped else buffer - 1
        if changed or last or stopped:
            keyframes.append(i)
    if len(keyframes) > 1 and keyframes[-1] - 1 == keyframes[-2]:
        keyframes.pop(-2)
    return keyframes


def demo_chains(
    n_frames: int,
    keyframes: Sequence[int],
    every: int,
    starts: Optional[Sequence[int]] = None,
) -> List[Tuple[int, int, int]]:
    """(observation frame, target keyframe frame, keyframes done before the observation).

    Every ``every``-th frame before the last keyframe (or each of ``starts``, when given) starts
    a chain frame -> next keyframe -> next keyframe ...; transitions between keyframes repeat on
    purpose (as in the original).
    """
    kf = sorted(keyframes)
    out: List[Tuple[int, int, int]] = []
    if not kf:
        return out
    first = range(0, kf[-1], max(1, every)) if starts is None else sorted(set(starts))
    for start in first:
        if start >= kf[-1]:
            continue
        obs = start
        for k in kf:
            if k <= obs:
                continue
            done = sum(1 for x in kf if x <= obs)
            out.append((obs, k, done))
            obs = k
    return out


def chain_starts(
    keyframes: Sequence[int], every: int, ring_frames: Iterable[int] = ()
) -> Optional[List[int]]:
    """Return the frames that start demo chains: None for every ``every``-th (demo_chains).

    With observation-time field targets and ring views recorded at some frames between the
    keyframes (``ring_frames``: collect's periodic sets), the chains start at those frames
    instead, so every observation a sample is made from has its own ring views; the keyframes'
    own ring views cover the observations along the chains. Frame 0 always starts one: it is
    the observation of keyframe 0 (collect's first observation set usually comes before the bag
    starts, and without frame 0 keyframe 0 would be seen only from a moving arm).
    """
    kf = set(keyframes)
    ring = sorted(f for f in ring_frames if f not in kf and f < max(kf, default=-1))
    return sorted({0, *ring}) if ring else None


# ----------------------------------------------------------------------------- SE(3) augmentation


def sample_se3_augmentation(
    rng: np.random.Generator, position: np.ndarray, bounds: Sequence[float], cfg: DataConfig
) -> np.ndarray:
    """Sample a 4x4 transform of link_base: a yaw about the keyframe position, then a translation.

    The yaw is a multiple of the step within +-max; the translation is up to +-fraction of the
    bounds' size per axis. Retries (up to cfg.se3_retries) until the moved keyframe stays inside
    the bounds; identity if none does.
    """
    b = np.asarray(bounds, dtype=np.float64)
    lo, hi = b[:3], b[3:]
    p = np.asarray(position, dtype=np.float64)
    steps = int(round(cfg.se3_yaw_deg / cfg.se3_yaw_step_deg))
    for _ in range(max(1, cfg.se3_retries)):
        yaw = np.deg2rad(cfg.se3_yaw_step_deg * rng.integers(-steps, steps + 1))
        t = (rng.uniform(-1.0, 1.0, 3)) * cfg.se3_translation_fraction * (hi - lo)
        rot = Rotation.from_euler('z', yaw).as_matrix()
        a = np.eye(4)
        a[:3, :3] = rot
        a[:3, 3] = p - rot @ p + t  # rotate about p, then translate
        q = a[:3, :3] @ p + a[:3, 3]
        if np.all(q >= lo) and np.all(q < hi):
            return a
    return np.eye(4)


def transform_pose(
    a: np.ndarray, position: np.ndarray, quaternion: np.ndarray
) -> Tuple[np.ndarray, np.ndarray]:
    """Apply a world transform to a pose: p' = A p, R' = R_A R (right for any orientation)."""
    p = a[:3, :3] @ np.asarray(position, dtype=np.float64) + a[:3, 3]
    r = Rotation.from_matrix(a[:3, :3]) * Rotation.from_quat(quaternion)
    return p, r.as_quat()


def transform_views(a: np.ndarray, views: Sequence[CameraView]) -> List[CameraView]:
    """Move cameras with the world transform (T' = A T): the back-projected points move by A."""
    return [
        CameraView(v.rgb, v.depth, v.K, a @ np.asarray(v.T_base_optical, dtype=np.float64))
        for v in views
    ]


def downscale_view(view: CameraView, size: Sequence[int]) -> CameraView:
    """Resize a view to size = (width, height): RGB area-averaged, depth nearest, K scaled.

    With the CameraInfo convention (pixel centre at integer u): cx' = (cx + 0.5) * s - 0.5.
    """
    w, h = int(size[0]), int(size[1])
    H, W = view.rgb.shape[:2]
    if (W, H) == (w, h):
        return view
    sx, sy = w / W, h / H
    rgb = np.asarray(Image.fromarray(view.rgb).resize((w, h), Image.BOX))
    # Nearest keeps depth values real (no averaging across edges or with holes).
    iy = np.minimum(((np.arange(h) + 0.5) / sy).astype(np.int64), H - 1)
    ix = np.minimum(((np.arange(w) + 0.5) / sx).astype(np.int64), W - 1)
    depth = view.depth[iy[:, None], ix[None, :]]
    k = np.array(view.K, dtype=np.float64).copy()
    k[0, 0] *= sx
    k[1, 1] *= sy
    k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return CameraView(rgb, depth.astype(np.float32), k, view.T_base_optical)


def make_sample(
    views: Sequence[CameraView],
    target_views: Sequence[CameraView],
    instruction: str,
    proprio: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    gripper_open: bool,
    ignore_collisions: bool,
    cfg: GNFactorConfig,
    voxelize: VoxelizeFn,
    rng: Optional[np.random.Generator] = None,
    target_feat: Optional[np.ndarray] = None,
) -> Sample:
    """Voxelise (after SE(3) augmentation when ``rng`` is given) and discretise one sample.

    Input cameras, field cameras and the target pose move with the same transform.
    """
    m = cfg.model
    if rng is not None:
        a = sample_se3_augmentation(rng, position, m.scene_bounds, cfg.data)
        views = transform_views(a, views)
        target_views = transform_views(a, target_views)
        position, quaternion = transform_pose(a, position, quaternion)
    vox = np.asarray(voxelize(views), dtype=np.float32)
    n = m.grid_size
    if vox.shape != (m.in_channels, n, n, n):
        raise ValueError(f'voxelize returned {vox.shape}, expected {(m.in_channels, n, n, n)}')
    target = encode_keyframe(
        position,
        quaternion,
        gripper_open,
        ignore_collisions,
        m.scene_bounds,
        n,
        m.rotation_resolution_deg,
    )
    return Sample(
        voxels=vox,
        instruction=instruction,
        proprio=np.asarray(proprio, dtype=np.float32),
        target=target,
        position=np.asarray(position),
        quaternion=np.asarray(quaternion),
        target_rgb=np.stack([v.rgb for v in target_views]),
        target_depth=np.stack([v.depth for v in target_views]).astype(np.float32),
        target_K=np.stack([v.K for v in target_views]).astype(np.float32),
        target_T=np.stack([v.T_base_optical for v in target_views]).astype(np.float64),
        target_feat=target_feat,
    )


# ----------------------------------------------------------------------------- cache


def _views_arrays(views: Sequence[CameraView]) -> dict:
    return {
        'rgb': np.stack([v.rgb for v in views]).astype(np.uint8),
        # Millimetres as uint16, the camera's own format (exact for 16UC1, 1 mm for the sim).
        'depth': np.clip(np.round(np.stack([v.depth for v in views]) * 1000.0), 0, 65535).astype(
            np.uint16
        ),
        'K': np.stack([v.K for v in views]).astype(np.float64),
        'T': np.stack([v.T_base_optical for v in views]).astype(np.float64),
    }


def episode_key(index: int, episode: Episode) -> str:
    """Shard name of an episode: stable across runs for resuming."""
    h = hashlib.sha256(
        f'{episode.name}|{episode.instruction}|{len(episode.frames)}'.encode()
    ).hexdigest()[:10]
    return f'ep_{index:06d}_{h}'


def _shard_stamp(d: DataConfig, samples: int, source_id: str = '') -> dict:
    """Return a shard's DONE record: what a resumed build must agree with to reuse it."""
    stamp = {'samples': samples, 'version': CACHE_VERSION, 'field_views': d.field_views}
    if source_id:
        stamp['source'] = source_id
    return stamp


def _reusable_done(shard: Path, d: DataConfig) -> Optional[dict]:
    """Return a finished shard's DONE record if this cache format and config can reuse it."""
    try:
        done = json.loads((shard / 'DONE').read_text())
    except (OSError, ValueError):
        return None
    # One made by another cache format or field-target choice is built again.
    same = all(done.get(k) == v for k, v in _shard_stamp(d, 0).items() if k != 'samples')
    return done if same else None


def _shard_of_source(out_dir: Path, index: int, source_id: str, d: DataConfig):
    """Return (name, samples) of the finished shard of episode `index` made from `source_id`.

    None when there is none: the caller then decodes the episode and checks by its key. This is
    what lets a restarted `train` check a cache of hundreds of episodes in seconds, where
    decoding every bag again took up to 12 s each on a busy 2-core machine.
    """
    if not source_id:
        return None
    for shard in sorted(out_dir.glob(f'ep_{index:06d}_*')):
        done = _reusable_done(shard, d)
        if done is not None and done.get('source') == source_id:
            return shard.name, done['samples']
    return None


def _write_shard(args) -> Tuple[str, int]:
    index, episode, out_dir, cfg_dict, teacher = args
    cfg = GNFactorConfig.from_dict(cfg_dict)
    d = cfg.data
    source_id = episode.source_id
    found = _shard_of_source(Path(out_dir), index, source_id, d)
    if found is not None:
        return found
    key = episode_key(index, episode)
    shard = Path(out_dir) / key
    done = _reusable_done(shard, d)
    if done is not None:
        if source_id and done.get('source') != source_id:
            # The same episode by its key (a shard from before fingerprints, or the recording
            # copied): record the fingerprint so that the next build finds it without decoding.
            done['source'] = source_id
            tmp_done = shard / '.DONE.tmp'
            tmp_done.write_text(json.dumps(done))
            os.replace(tmp_done, shard / 'DONE')
        return key, done['samples']
    frames = episode.frames
    if not frames:
        raise ValueError(f'episode {episode.name or index}: no frames')
    vel = np.stack([f.joint_velocities for f in frames])
    grip_open = gripper_open_states(
        np.array([f.gripper_joint for f in frames]), d.gripper_open_threshold
    )
    marks = np.array([f.keyframe_mark for f in frames])
    kfs = extract_keyframes(
        vel, grip_open, marks, d.keyframe_velocity_threshold, d.keyframe_cooldown
    )
    # Observation-time targets (the default): one target group per observation frame, the views
    # recorded with that frame; keyframe targets: one per keyframe, the views at that keyframe.
    observation = d.field_views == 'observation'
    ring = [i for i, f in enumerate(frames) if f.target_views is not None] if observation else []
    starts = chain_starts(kfs, d.demo_augmentation_every, ring)
    chains = demo_chains(len(frames), kfs, d.demo_augmentation_every, starts)
    obs_frames = sorted({c[0] for c in chains})
    obs_pos = {f: i for i, f in enumerate(obs_frames)}
    kf_pos = {k: i for i, k in enumerate(kfs)}
    groups = obs_frames if observation else kfs
    tmp = shard.with_name(f'.{key}.tmp')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    if obs_frames:
        for name, arr in _views_arrays([v for f in obs_frames for v in frames[f].views]).items():
            nv = len(frames[obs_frames[0]].views)
            np.save(tmp / f'obs_{name}.npy', arr.reshape((len(obs_frames), nv) + arr.shape[1:]))
        # Groups can differ in size (a frame with ring views, one with its input views only):
        # the views are stored flat, group g being tgt_*[tgt_offsets[g]:tgt_offsets[g + 1]].
        tgt_groups = [
            [
                downscale_view(v, d.target_size)
                for v in (
                    frames[g].target_views
                    if frames[g].target_views is not None
                    else frames[g].views
                )
            ]
            for g in groups
        ]
        tgt = [v for group in tgt_groups for v in group]
        np.save(tmp / 'tgt_offsets.npy', np.cumsum([0] + [len(g) for g in tgt_groups]))
        for name, arr in _views_arrays(tgt).items():
            np.save(tmp / f'tgt_{name}.npy', arr)
        if teacher is not None:
            feats = np.stack([teacher.features(v.rgb) for v in tgt]).astype(np.float16)
            np.save(tmp / 'tgt_feat.npy', feats)
    rows = []
    for obs, k, done in chains:
        f_obs, f_k = frames[obs], frames[k]
        prev = frames[max(k - 1, 0)]
        rows.append(
            {
                'obs': obs_pos[obs],
                'kf': kf_pos[k],
                'tgt': obs_pos[obs] if observation else kf_pos[k],
                'proprio': proprio_vector(
                    bool(grip_open[obs]),
                    f_obs.finger_positions,
                    done,
                    d.episode_length,
                    d.finger_range,
                ).tolist(),
                'position': np.asarray(f_k.tcp_position, dtype=np.float64).tolist(),
                'quaternion': np.asarray(f_k.tcp_quaternion, dtype=np.float64).tolist(),
                'gripper_open': bool(grip_open[k]),
                'ignore_collisions': bool(prev.ignore_collisions),
            }
        )
    meta = {
        'instruction': episode.instruction,
        'name': episode.name,
        'episode': {'instruction': episode.instruction, **episode.info},
        'keyframes': kfs,
        'field_views': d.field_views,
        'samples': rows,
    }
    (tmp / 'samples.json').write_text(json.dumps(meta))
    (tmp / 'DONE').write_text(json.dumps(_shard_stamp(d, len(rows), source_id)))
    if shard.exists():
        shutil.rmtree(shard)
    os.replace(tmp, shard)
    return key, len(rows)


def build_cache(
    episodes: Iterable[Episode],
    out_dir: str,
    cfg: GNFactorConfig,
    workers: int = 0,
    teacher=None,
    progress: bool = True,
) -> dict:
    """Write (or complete) a sample cache from episodes; returns the manifest.

    One shard directory per episode (memory-mappable .npy arrays + samples.json), written under a
    temporary name and renamed when complete, so an interrupted build resumes where it stopped.
    A finished shard whose DONE record holds the episode's ``source_id`` (a bag's fingerprint)
    is reused without decoding the episode again.
    ``workers`` > 0 builds shards in parallel processes.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg_dict = cfg.to_dict()
    jobs = ((i, ep, str(out), cfg_dict, teacher) for i, ep in enumerate(episodes))
    results = []
    bar = tqdm(desc='cache', unit='episode', disable=not progress)
    if workers > 0:
        with mp.get_context('fork').Pool(workers) as pool:
            for res in pool.imap(_write_shard, jobs):
                results.append(res)
                bar.update(1)
    else:
        for job in jobs:
            results.append(_write_shard(job))
            bar.update(1)
    bar.close()
    manifest = {
        'version': CACHE_VERSION,
        'scene_bounds': list(cfg.model.scene_bounds),
        'grid_size': cfg.model.grid_size,
        'data': cfg_dict['data'],
        'teacher': getattr(teacher, 'name', None),
        'shards': [{'name': k, 'samples': n} for k, n in results],
        'samples': int(sum(n for _, n in results)),
    }
    (out / 'manifest.json').write_text(json.dumps(manifest, indent=1))
    return manifest


def fill_teacher_features(cache_dir: str, teacher, progress: bool = True) -> int:
    """Give every shard of a sample cache its teacher's features of the target views.

    A shard without `tgt_feat.npy`, or whose cache was filled by another teacher (manifest
    `teacher`), gets [views, channels, h, w] float16 features of its `tgt_rgb.npy` (the target
    views, flat; written atomically); the manifest then names the teacher. Returns the shards
    filled.
    """
    from tqdm import tqdm

    out = Path(cache_dir)
    mpath = out / 'manifest.json'
    manifest = json.loads(mpath.read_text())
    same = manifest.get('teacher') == teacher.name
    todo = [
        sh['name']
        for sh in manifest['shards']
        if not (same and (out / sh['name'] / 'tgt_feat.npy').is_file())
        and (out / sh['name'] / 'tgt_rgb.npy').is_file()
    ]
    for name in tqdm(todo, desc='teacher features', unit='episode', disable=not progress):
        rgb = np.load(out / name / 'tgt_rgb.npy')  # [N, h, w, 3] uint8
        feats = np.stack([teacher.features(img) for img in rgb]).astype(np.float16)
        tmp = out / name / '.tgt_feat.tmp.npy'
        np.save(tmp, feats)
        os.replace(tmp, out / name / 'tgt_feat.npy')
    if todo or not same:
        manifest['teacher'] = teacher.name
        tmp = out / '.manifest.json.tmp'
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, mpath)
    return len(todo)


class SampleCache:
    """Random access to cached samples; voxelises (with optional SE(3) augmentation) on read."""

    def __init__(
        self,
        cache_dir: str,
        cfg: GNFactorConfig,
        voxelize: VoxelizeFn,
        augment: bool = False,
        seed: int = 0,
    ):
        self.dir = Path(cache_dir)
        mpath = self.dir / 'manifest.json'
        if not mpath.is_file():
            raise FileNotFoundError(
                f'sample cache {self.dir}: manifest.json missing (build it first)'
            )
        self.manifest = json.loads(mpath.read_text())
        if self.manifest.get('version') != CACHE_VERSION:
            raise ValueError(
                f'sample cache {self.dir}: version {self.manifest.get("version")}, want '
                f'{CACHE_VERSION}: build it again (train --data BAGS rebuilds OUT/sample_cache '
                f'in place, keeping nothing of the old format)'
            )
        made = self.manifest.get('data', {}).get('field_views')
        if made != cfg.data.field_views:
            raise ValueError(
                f'sample cache {self.dir}: its field targets are {made!r} views but the config '
                f'asks for data.field_views {cfg.data.field_views!r}; build it again with this '
                f'config, or set data.field_views: {made}'
            )
        if int(self.manifest['grid_size']) != cfg.model.grid_size or any(
            abs(a - b) > 1e-9 for a, b in zip(self.manifest['scene_bounds'], cfg.model.scene_bounds)
        ):
            raise ValueError(
                f'sample cache {self.dir}: bounds/grid {self.manifest["scene_bounds"]} / '
                f"{self.manifest['grid_size']} differ from the config's"
            )
        self.cfg, self.voxelize, self.augment, self.seed = cfg, voxelize, augment, seed
        # Samples read so far: each read's augmentation is drawn from (seed, index, calls); train
        # sets it on resume so the draws go on as in an uninterrupted run.
        self.calls = 0
        self.index: List[Tuple[str, int]] = []
        self._meta: dict = {}
        for sh in self.manifest['shards']:
            meta = json.loads((self.dir / sh['name'] / 'samples.json').read_text())
            self._meta[sh['name']] = meta
            self.index += [(sh['name'], i) for i in range(len(meta['samples']))]
        self._arrays: dict = {}

    def __len__(self) -> int:
        return len(self.index)

    def instructions(self) -> List[str]:
        """Distinct instructions (to pre-encode)."""
        return sorted({m['instruction'] for m in self._meta.values()})

    def episode_infos(self) -> List[dict]:
        """Return one dict per cached episode, in shard order.

        Each has the instruction and, where the shard knows them, task, variation, seed and bag
        (shards cached before 2026-12-20 have only the instruction).
        """
        return [
            dict(m.get('episode') or {'instruction': m['instruction']}) for m in self._meta.values()
        ]

    def task_names(self) -> List[str]:
        """For each sample (in index order), its episode's task ('' where the shard has none)."""
        tasks = {s: str((m.get('episode') or {}).get('task', '')) for s, m in self._meta.items()}
        return [tasks[shard] for shard, _ in self.index]

    def keyframe_numbers(self) -> List[int]:
        """For each sample (in index order), the number of the keyframe it targets (0-based)."""
        return [int(self._meta[shard]['samples'][i]['kf']) for shard, i in self.index]

    def _arr(self, shard: str, name: str) -> Optional[np.ndarray]:
        key = (shard, name)
        if key not in self._arrays:
            p = self.dir / shard / f'{name}.npy'
            self._arrays[key] = np.load(p, mmap_mode='r') if p.is_file() else None
        return self._arrays[key]

    def _target_range(self, shard: str, group: int) -> slice:
        offsets = self._arr(shard, 'tgt_offsets')
        return slice(int(offsets[group]), int(offsets[group + 1]))

    def _views(self, shard: str, prefix: str, i) -> List[CameraView]:
        rgb, depth = self._arr(shard, f'{prefix}_rgb')[i], self._arr(shard, f'{prefix}_depth')[i]
        ks, ts = self._arr(shard, f'{prefix}_K')[i], self._arr(shard, f'{prefix}_T')[i]
        return [
            CameraView(
                np.asarray(rgb[v]),
                np.asarray(depth[v], dtype=np.float32) / 1000.0,
                np.asarray(ks[v]),
                np.asarray(ts[v]),
            )
            for v in range(rgb.shape[0])
        ]

    def __getitem__(self, idx: int) -> Sample:
        shard, i = self.index[idx]
        meta = self._meta[shard]
        row = meta['samples'][i]
        feat = self._arr(shard, 'tgt_feat')
        self.calls += 1
        # Seeded per (seed, sample, call): reproducible runs, a new draw each time a sample is read.
        rng = np.random.default_rng([self.seed, idx, self.calls]) if self.augment else None
        group = self._target_range(shard, row['tgt'])
        return make_sample(
            self._views(shard, 'obs', row['obs']),
            self._views(shard, 'tgt', group),
            meta['instruction'],
            np.asarray(row['proprio'], dtype=np.float32),
            np.asarray(row['position']),
            np.asarray(row['quaternion']),
            row['gripper_open'],
            row['ignore_collisions'],
            self.cfg,
            self.voxelize,
            rng,
            None if feat is None else np.asarray(feat[group]),
        )
