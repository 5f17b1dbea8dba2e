"""Core of the `act` node (no rclpy): checkpoint -> one keyframe per observation, and the loop.

Frames and units: every position is metres in ``link_base``, quaternions are x, y, z, w; times
are integer nanoseconds of the node's ROS clock (the camera stamps' clock in the sim).

- :class:`PolicyRunner` loads a checkpoint (validated by ``checkpoint.load_model``), refuses
  one whose scene bounds or grid differ from the voxelizer's, turns a /gnfactor/voxels cloud into
  the dense observation with the perception package's own functions, and infers one keyframe
  (the argmax of every head, decoded by ``action.decode_keyframe``; optionally the translation
  refined below the cell size by ``action.refine_position``) plus the top translation cells for
  RViz.
- :class:`EpisodeLoop` is the keyframe loop as a state machine: instruction -> wait for a cloud
  stamped after the last keyframe finished and a fresh /joint_states -> infer -> publish -> wait
  for SUCCEEDED/ABORTED -> repeat until the budget is spent; estop, an empty instruction or an
  error end the episode and cancel an inference in flight (its result is dropped).
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import nn

from gnfactor_perception.voxel_cloud import sparse_from_cloud
from gnfactor_perception.voxelization import DenseGrid, SparseVoxels, VoxelGridSpec

from .action import Keyframe, decode_keyframe, proprio_vector, refine_position
from .card import ModelCard, TrainedInstructions, read_card
from .checkpoint import check_scene, load_model
from .config import GNFactorConfig
from .data import proprio_gripper_open
from .language import CachedEncoder, build_language_encoder
from .model import decode_outputs

PRECISIONS = ('fp32', 'bf16', 'fp16')
# GoalStatus codes (action_msgs/GoalStatus) the loop reacts to.
STATUS_SUCCEEDED, STATUS_ABORTED = 4, 6
FINAL_STATUSES = {STATUS_SUCCEEDED: 'SUCCEEDED', STATUS_ABORTED: 'ABORTED'}


# ----------------------------------------------------------------------------- model preparation


def _fold_into(conv: nn.Module, bn: nn.BatchNorm3d, out_dim: int) -> None:
    """Fold an eval-mode BatchNorm into the preceding conv's weight and bias (in place)."""
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    shape = [1] * conv.weight.dim()
    shape[out_dim] = -1
    bias = conv.bias.detach() if conv.bias is not None else torch.zeros_like(bn.running_mean)
    with torch.no_grad():
        conv.weight.mul_(scale.view(shape))
        new_bias = (bias - bn.running_mean) * scale + bn.bias.detach()
    conv.bias = nn.Parameter(new_bias)


def fold_batchnorm(module: nn.Module) -> int:
    """Fold every Conv3d/ConvTranspose3d + BatchNorm3d pair of the voxel UNet for inference.

    Exact up to float rounding in eval mode (BN is then an affine map per channel); saves one
    pass over every 100^3 feature map. Returns how many pairs were folded. Inference only: the
    module must not be trained afterwards.
    """
    from .encoder import ConvBNAct, DeconvBNAct

    folded = 0
    for sub in list(module.modules()):
        if isinstance(sub, ConvBNAct) and isinstance(sub[1], nn.BatchNorm3d):
            _fold_into(sub[0], sub[1], out_dim=0)
            sub[1] = nn.Identity()
            folded += 1
        elif isinstance(sub, DeconvBNAct) and isinstance(sub.bn, nn.BatchNorm3d):
            _fold_into(sub.conv, sub.bn, out_dim=1)  # ConvTranspose weight: [in, out, k, k, k]
            sub.bn = nn.Identity()
            folded += 1
    return folded


def resolve_precision(device: str, precision: str) -> str:
    """Return the precision 'auto' stands for on this machine; any other value unchanged.

    'auto': bf16 where the hardware runs it fast (a CUDA device with bf16, or a CPU with
    oneDNN's bf16 path: AVX-512 or AMX), else fp32. Why: on a CPU without them bf16 autocast is
    emulated, 2.7x slower than fp32 (sim50, one thread, AMD EPYC Zen 3: 3203 against 1174 ms,
    docs/performance.md).
    """
    if precision != 'auto':
        return precision
    if str(device).startswith('cuda'):
        return 'bf16' if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else 'fp32'
    return 'bf16' if torch.ops.mkldnn._is_mkldnn_bf16_supported() else 'fp32'


def check_precision(device: str, precision: str) -> None:
    """Raise ValueError for an unknown precision or one the device cannot run (fp16 on CPU)."""
    if precision not in PRECISIONS:
        raise ValueError(f'precision must be one of {PRECISIONS}, got {precision!r}')
    if precision == 'fp16' and not str(device).startswith('cuda'):
        raise ValueError('precision fp16 needs a CUDA device (use bf16 on the CPU)')
    if str(device).startswith('cuda') and not torch.cuda.is_available():
        raise ValueError(f'device {device!r}: CUDA is not available on this machine')


# ----------------------------------------------------------------------------- inference


@dataclass(frozen=True)
class Prediction:
    """One inferred keyframe and what RViz shows of it (metres, link_base)."""

    keyframe: Keyframe
    trans_index: np.ndarray  # (3,) cell (i, j, k) of the translation argmax
    top_positions: np.ndarray  # (k, 3) centres of the most probable translation cells
    top_probabilities: np.ndarray  # (k,) their softmax probabilities over all cells
    timings_ms: Dict[str, float]  # dense, forward, decode, total


def in_scene(position: Sequence[float], spec: VoxelGridSpec) -> bool:
    """Return True when a position (m, link_base) is finite and in [min, max) of the scene box."""
    p = np.asarray(position, dtype=np.float64)
    return bool(np.all(np.isfinite(p)) and np.all(p >= spec.lower) and np.all(p < spec.upper))


def proprio_from_drive_joint(
    drive_joint: float,
    keyframe_index: int,
    cfg: GNFactorConfig,
    commanded_open: Optional[bool] = None,
) -> np.ndarray:
    """Return the proprio vector the model was trained with, from /joint_states drive_joint (rad).

    gripper_open: ``data.proprio_gripper_open`` (the last reached keyframe's command, else
    drive_joint < data.gripper_open_threshold), as the sample cache labels frames; both finger
    values = drive_joint (the xArm gripper's finger joints mimic it; the training frames store
    [drive_joint, drive_joint]); time from the number of keyframes already executed
    (``action.proprio_vector``).
    """
    d = cfg.data
    is_open = proprio_gripper_open(drive_joint, commanded_open, d.gripper_open_threshold)
    return proprio_vector(
        is_open, [drive_joint, drive_joint], keyframe_index, d.episode_length, d.finger_range
    )


class InputError(ValueError):
    """A refused input; `kind` is a short stable key (for throttling log lines per problem)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


# How far drive_joint may lie outside data.finger_range before /joint_states is refused (rad);
# within it the value is clipped to the range (driver noise around 0 and 0.85).
DRIVE_JOINT_MARGIN = 0.1


def drive_joint_from_joint_state(
    names: Sequence[str],
    positions: Sequence[float],
    cfg: GNFactorConfig,
    joint: str = 'drive_joint',
) -> float:
    """Return the gripper's `joint` position (rad) from a /joint_states message's name and position.

    Raises InputError (a ValueError) saying what is wrong: name and position of different
    lengths, the joint missing or named twice, a NaN or infinite value, or one more than
    DRIVE_JOINT_MARGIN outside the checkpoint's data.finger_range (0 .. 0.85: no xArm gripper
    reading).
    """
    names, n_pos = list(names), len(positions)
    if len(names) != n_pos:
        raise InputError('lengths', f'name has {len(names)} entries but position has {n_pos}')
    count = names.count(joint)
    if count == 0:
        shown = names[:10] + (['...'] if len(names) > 10 else [])
        raise InputError('missing', f'no {joint} in name {shown}')
    if count > 1:
        raise InputError('duplicate', f'{joint} is named {count} times')
    value = float(positions[names.index(joint)])
    if not math.isfinite(value):
        raise InputError('nan' if math.isnan(value) else 'inf', f'{joint} position is {value}')
    lo, hi = (float(v) for v in cfg.data.finger_range)
    if not lo - DRIVE_JOINT_MARGIN <= value <= hi + DRIVE_JOINT_MARGIN:
        raise InputError(
            'range',
            f'{joint} position {value:.4g} rad is outside [{lo - DRIVE_JOINT_MARGIN:.2f}, '
            f"{hi + DRIVE_JOINT_MARGIN:.2f}] (the gripper's range {lo:g} .. {hi:g} +- "
            f'{DRIVE_JOINT_MARGIN:g})',
        )
    return value


class PolicyRunner:
    """A loaded policy on a device and precision, with a reused dense grid and cached language.

    Not thread-safe: one inference at a time (the node runs them on one worker thread).
    """

    def __init__(
        self,
        model: nn.Module,
        cfg: GNFactorConfig,
        device: str = 'cpu',
        precision: str = 'fp32',
        encoder: Optional[CachedEncoder] = None,
        top_k: int = 20,
        fold_bn: bool = True,
        refine_radius: int = 0,
        instruction_cache_size: Optional[int] = None,
    ) -> None:
        check_precision(device, precision)
        if top_k < 1:
            raise ValueError(f'top_k must be >= 1, got {top_k}')
        if refine_radius < 0:
            raise ValueError(
                f'translation refinement radius must be >= 0 cells, got {refine_radius}'
            )
        self.refine_radius = int(refine_radius)
        self.cfg = cfg
        self.card: Optional[ModelCard] = None  # from_checkpoint sets the checkpoint's card
        self.device = torch.device(device)
        self.precision = precision
        self.top_k = int(top_k)
        model = model.eval()
        if fold_bn:
            fold_batchnorm(model)
        # oneDNN's bf16 (AMX) convolutions are fastest on channels-last volumes; fp32 is not.
        self.channels_last = precision != 'fp32'
        self._dtype = {'fp32': torch.float32, 'bf16': torch.bfloat16, 'fp16': torch.float16}[
            precision
        ]
        if self.channels_last:
            model = model.to(memory_format=torch.channels_last_3d)
        self.model = model.to(self.device)
        m = cfg.model
        self.spec = VoxelGridSpec(tuple(m.scene_bounds), m.grid_size)
        self.grid = DenseGrid(self.spec)
        # instruction_cache_size: the LRU bound of the encoded instructions (None: unbounded).
        self.encoder = (
            encoder
            if encoder is not None
            else build_language_encoder(cfg.language, instruction_cache_size)
        )
        if self.encoder.width != cfg.language.width:
            raise ValueError(
                f'language encoder gives {self.encoder.width}-wide tokens, the checkpoint '
                f'takes {cfg.language.width}'
            )

    @classmethod
    def from_checkpoint(
        cls,
        path: str,
        scene_bounds: Optional[Sequence[float]] = None,
        grid_size: Optional[int] = None,
        device: str = 'cpu',
        precision: str = 'fp32',
        top_k: int = 20,
        encoder: Optional[CachedEncoder] = None,
        refine_radius: int = 0,
        instruction_cache_size: Optional[int] = None,
    ) -> 'PolicyRunner':
        """Load and validate a checkpoint directory; refuse one whose bounds/grid are not the given.

        Raises FileNotFoundError (no such directory) or ValueError naming the problem (corrupted
        weights, tensors that do not fit, scene bounds or grid size mismatch, bad device/precision,
        a card.json that is unreadable or describes other weights). The runner's ``card`` is the
        checkpoint's model card, or None when it has none.
        """
        if not path:
            raise FileNotFoundError(
                'no checkpoint given (parameter checkpoint: a checkpoint directory '
                'with model.safetensors, config.yaml and manifest.json)'
            )
        precision = resolve_precision(device, precision)
        check_precision(device, precision)
        model, cfg, manifest = load_model(path, with_field=False, device='cpu')
        card = read_card(path, manifest.get('model_sha256'))  # CardError (a ValueError)
        if scene_bounds is not None or grid_size is not None:
            try:
                check_scene(
                    cfg,
                    cfg.model.scene_bounds if scene_bounds is None else scene_bounds,
                    cfg.model.grid_size if grid_size is None else grid_size,
                )
            except ValueError as exc:
                raise ValueError(
                    f"checkpoint {path}: the voxelizer's {exc} (parameters scene_bounds/"
                    "grid_size must be the voxelizer's)"
                ) from None
        runner = cls(
            model,
            cfg,
            device,
            precision,
            encoder,
            top_k,
            refine_radius=refine_radius,
            instruction_cache_size=instruction_cache_size,
        )
        runner.card = card
        return runner

    # -- inputs -----------------------------------------------------------------------------
    def decode_cloud(self, msg: Any) -> SparseVoxels:
        """SparseVoxels of a /gnfactor/voxels PointCloud2 (duck-typed) under the checkpoint's grid.

        Raises ValueError (naming the field) for a wrong frame, layout, or cells/points that do
        not fit the checkpoint's bounds and grid (the voxelizer runs with other ones).
        """
        frame = getattr(msg.header, 'frame_id', 'link_base')
        if frame != 'link_base':
            raise ValueError(f"header.frame_id is {frame!r}, expected 'link_base'")
        try:
            return sparse_from_cloud(msg, self.spec)
        except ValueError as exc:
            if 'lie in their cells' not in str(exc) and 'outside a grid' not in str(exc):
                raise  # a malformed cloud (NaN, layout): its own message says it all
            raise ValueError(
                f"{exc}; the voxelizer's scene_bounds/grid_size may differ from the "
                f"checkpoint's {list(self.spec.bounds)} / {self.spec.grid_size}"
            ) from None

    def instruction_features(self, instruction: str) -> torch.Tensor:
        """Token features [1, tokens, width] on the device; encoded once per instruction."""
        return self.encoder.encode([instruction]).to(self.device)

    def _autocast(self):
        if self.precision == 'fp32':
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self._dtype)

    def predict(
        self,
        sparse: SparseVoxels,
        instruction: str,
        drive_joint: float,
        keyframe_index: int,
        commanded_open: Optional[bool] = None,
    ) -> Prediction:
        """Infer one keyframe (link_tcp target, m, link_base) from an observation and the state.

        drive_joint: gripper joint in radians (0 open .. 0.85 closed); keyframe_index: keyframes
        already executed in this episode (the time feature); commanded_open: the gripper command
        of the last keyframe reached in this episode (None before one: drive_joint decides).
        """
        t0 = time.perf_counter()
        dense = self.grid.update(sparse)
        vox = torch.from_numpy(dense)[None]
        if self.channels_last:
            # Cast while transposing: one pass writing half the bytes (autocast would cast anyway).
            vox = vox.to(dtype=self._dtype, memory_format=torch.channels_last_3d)
        vox = vox.to(self.device, non_blocking=True)
        pro = torch.from_numpy(
            proprio_from_drive_joint(drive_joint, keyframe_index, self.cfg, commanded_open)
        )[None].to(self.device)
        lang = self.instruction_features(instruction)
        t1 = time.perf_counter()
        with torch.inference_mode(), self._autocast():
            out = self.model(vox, pro, lang)
        trans = out['trans'][0].float().flatten()
        k = min(self.top_k, trans.numel())
        softmax = torch.softmax(trans, 0)
        probs, flat = softmax.topk(k)
        target = decode_outputs(
            {name: out[name].float() for name in ('trans', 'rot', 'grip', 'coll')}
        )[0]
        probs, flat = probs.cpu().numpy(), flat.cpu().numpy()  # synchronises a CUDA device
        t2 = time.perf_counter()
        m = self.cfg.model
        kf = decode_keyframe(target, m.scene_bounds, m.grid_size, m.rotation_resolution_deg)
        if self.refine_radius:
            g = m.grid_size
            kf = dataclasses.replace(
                kf,
                position=refine_position(
                    softmax.reshape(g, g, g).cpu().numpy(),
                    target.trans_index,
                    self.refine_radius,
                    m.scene_bounds,
                ),
            )
        top = self.spec.cell_centres(self.spec.unravel_index(flat.astype(np.int64)))
        t3 = time.perf_counter()
        return Prediction(
            kf,
            np.asarray(target.trans_index),
            np.asarray(top, dtype=np.float64),
            probs.astype(np.float64),
            {
                'dense': 1e3 * (t1 - t0),
                'forward': 1e3 * (t2 - t1),
                'decode': 1e3 * (t3 - t2),
                'total': 1e3 * (t3 - t0),
            },
        )

    def warm_up(self) -> float:
        """One forward on an empty grid (oneDNN/CUDA set-up off the first keyframe); seconds."""
        t0 = time.perf_counter()
        self.predict(SparseVoxels.empty(), '', 0.0, 0)
        return time.perf_counter() - t0


# Longest voxelizer diagnostics value parsed (scene_bounds, grid_size); a longer one is refused.
MAX_DIAGNOSTIC_VALUE = 200


def voxelizer_mismatch(values: Mapping[str, str], spec: VoxelGridSpec) -> Optional[str]:
    """Compare the voxelizer's /diagnostics values `scene_bounds`, `grid_size` with the policy's.

    Returns None when they match (or are absent), else a message saying what differs.
    """
    problems = []
    for key in ('grid_size', 'scene_bounds'):
        if key in values and len(str(values[key])) > MAX_DIAGNOSTIC_VALUE:
            return (
                f'voxelizer {key} is {len(str(values[key]))} characters long '
                f'(at most {MAX_DIAGNOSTIC_VALUE})'
            )
    if 'grid_size' in values:
        try:
            grid = int(values['grid_size'])
        except ValueError:
            return f'voxelizer grid_size {values["grid_size"]!r} is not an integer'
        if grid != spec.grid_size:
            problems.append(f'grid_size {grid} (checkpoint: {spec.grid_size})')
    if 'scene_bounds' in values:
        try:
            bounds = [float(v) for v in ast.literal_eval(values['scene_bounds'])]
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            return f'voxelizer scene_bounds {values["scene_bounds"]!r} is not a list of 6 numbers'
        if len(bounds) != 6 or not np.allclose(bounds, spec.bounds, rtol=0.0, atol=1e-6):
            problems.append(f'scene_bounds {bounds} (checkpoint: {list(spec.bounds)})')
    return None if not problems else 'the voxelizer runs with ' + ' and '.join(problems)


# ----------------------------------------------------------------------------- RViz geometry


def axes_segments(
    position: Sequence[float], quaternion: Sequence[float], length: float = 0.1
) -> np.ndarray:
    """Start/end points [3 (x, y, z axis), 2, 3] of a pose's axes (m, link_base; xyzw)."""
    p = np.asarray(position, dtype=np.float64)
    r = Rotation.from_quat(np.asarray(quaternion, dtype=np.float64)).as_matrix()
    return np.stack([np.stack([p, p + length * r[:, a]]) for a in range(3)])


def probability_colours(probabilities: Sequence[float]) -> np.ndarray:
    """RGBA [k, 4] in [0, 1]: blue (least) to red (most probable), relative to the top cell."""
    p = np.asarray(probabilities, dtype=np.float64)
    rel = p / p.max() if p.size and p.max() > 0 else np.zeros_like(p)
    return np.stack([rel, np.zeros_like(rel), 1.0 - rel, 0.3 + 0.6 * rel], axis=1)


# ----------------------------------------------------------------------------- episode loop


class Phase(enum.Enum):
    """Where the keyframe loop is."""

    IDLE = 'idle'
    WAIT_OBSERVATION = 'waiting for observation'
    INFERRING = 'inferring'
    WAIT_STATUS = 'waiting for status'


@dataclass(frozen=True)
class Job:
    """One inference to run: the observation and state it starts from."""

    episode: int
    generation: int
    keyframe_index: int
    instruction: str
    observation: Any  # the decoded cloud (SparseVoxels)
    cloud_stamp_ns: int
    drive_joint: float
    commanded_open: Optional[bool] = None  # the last reached keyframe's gripper command


@dataclass
class EpisodeEvent:
    """Something to publish on /gnfactor/policy/episode (a JSON object)."""

    data: Dict[str, Any]


@dataclass
class EpisodeLoop:
    """The keyframe loop's state (thread-safety is the caller's: one lock around every call).

    budget: keyframes per episode, taken by each episode at its start (a new value, act's
    keyframe_budget set at run time, counts from the next episode); max_joint_state_age_ns: the
    newest /joint_states must be younger than this to act; status_timeout_ns: no final status
    for a published keyframe within this ends the episode with an error; resend_period_ns: a
    published keyframe that got no status at all (not even EXECUTING) within this is published
    again, with its stamp (0: never). DDS
    discovery is not symmetric: our publisher can match the motion node's subscription before that
    subscription matches us, and the motion node then never sees the keyframe. The motion node
    executes a stamp once and answers a repeat with the status it already has.
    """

    budget: int
    max_joint_state_age_ns: int
    status_timeout_ns: int
    resend_period_ns: int = 1_000_000_000
    max_instruction_length: int = 512  # characters; a longer instruction is refused
    # The checkpoint card's instructions (None: no card, nothing to check against). An instruction
    # not among them starts with 'trained': false and the nearest trained ones in its `started`
    # event, or with refuse_unknown is refused.
    trained: Optional[TrainedInstructions] = None
    refuse_unknown: bool = False
    max_cloud_future_ns: int = 1_000_000_000  # a cloud stamped later than now + this is refused
    phase: Phase = Phase.IDLE
    episode: int = 0
    generation: int = 0
    instruction: str = ''
    keyframe_index: int = 0
    episode_budget: int = 0  # the running episode's budget (budget at its start)
    finished_ns: int = 0  # the last keyframe's end (or the episode's start)
    pending: Optional[Tuple[int, int]] = None  # stamp (sec, nanosec) of the keyframe in flight
    sent_ns: int = 0
    acknowledged: bool = False  # some status arrived for the keyframe in flight
    resent_ns: int = 0
    resends: int = 0  # repeats of the keyframe in flight
    outcomes: List[str] = field(default_factory=list)
    estop: bool = False
    observation: Any = None
    cloud_stamp_ns: int = -1
    drive_joint: Optional[float] = None
    joint_stamp_ns: int = -1
    issued_total: int = 0
    pending_gripper_open: Optional[bool] = None  # the keyframe in flight's gripper command
    commanded_open: Optional[bool] = None  # the last SUCCEEDED keyframe's, this episode

    def __post_init__(self) -> None:
        if self.budget < 1:
            raise ValueError(f'keyframe budget must be >= 1, got {self.budget}')
        if self.max_instruction_length < 1:
            raise ValueError(
                f'max_instruction_length must be >= 1, got {self.max_instruction_length}'
            )

    @property
    def active(self) -> bool:
        """An episode is running."""
        return self.phase is not Phase.IDLE

    # -- inputs -----------------------------------------------------------------------------
    def start(self, instruction: str, now_ns: int) -> List[EpisodeEvent]:
        """Take a new instruction: end a running episode, start one at keyframe 0 ('' only ends).

        An instruction over max_instruction_length characters is refused (a `refused` event
        with the reason and the start of the text) and changes nothing: a running episode goes on.
        With ``trained`` set, the `started` event says whether the instruction is a trained one
        ('trained') and, if not, the nearest trained ones ('nearest_trained'); with
        ``refuse_unknown`` too an untrained instruction is refused like a too-long one.
        """
        if len(instruction) > self.max_instruction_length:
            preview = instruction[:80] + '...'
            return [
                EpisodeEvent(
                    {
                        'event': 'refused',
                        'instruction': preview,
                        'reason': f'instruction too long: {len(instruction)} characters, at most '
                        f'{self.max_instruction_length} (max_instruction_length)',
                    }
                )
            ]
        checked = {}
        if instruction and self.trained is not None:
            known = self.trained.known(instruction)
            checked = {'trained': known}
            if not known:
                checked['nearest_trained'] = self.trained.nearest(instruction)
                if self.refuse_unknown:
                    return [
                        EpisodeEvent(
                            {
                                'event': 'refused',
                                'instruction': instruction,
                                'reason': 'not an instruction the checkpoint was trained on '
                                '(refuse_unknown_instructions); nearest trained: '
                                + '; '.join(repr(i) for i in checked['nearest_trained']),
                                **checked,
                            }
                        )
                    ]
        events = []
        if self.active:
            events += self.end(
                'instruction cleared' if not instruction else 'new instruction', now_ns
            )
        if not instruction:
            return events
        if self.estop:
            return events + [
                EpisodeEvent(
                    {'event': 'refused', 'instruction': instruction, 'reason': 'estop active'}
                )
            ]
        self.episode += 1
        self.generation += 1
        self.instruction = instruction
        self.keyframe_index = 0
        self.episode_budget = self.budget
        self.finished_ns = now_ns
        self.outcomes = []
        self.commanded_open = None
        self.phase = Phase.WAIT_OBSERVATION
        return events + [
            EpisodeEvent(
                {
                    'event': 'started',
                    'episode': self.episode,
                    'instruction': instruction,
                    'budget': self.episode_budget,
                    **checked,
                }
            )
        ]

    def end(self, reason: str, now_ns: int) -> List[EpisodeEvent]:
        """End the running episode (cancels an inference in flight); nothing when idle."""
        if not self.active:
            return []
        self.generation += 1  # a result of the old generation is dropped
        self.phase = Phase.IDLE
        self.pending = None
        return [
            EpisodeEvent(
                {
                    'event': 'finished',
                    'episode': self.episode,
                    'reason': reason,
                    'keyframes': self.keyframe_index,
                    'outcomes': list(self.outcomes),
                    'instruction': self.instruction,
                }
            )
        ]

    def set_estop(self, active: bool, now_ns: int) -> List[EpisodeEvent]:
        """/gnfactor/estop: true ends the episode and refuses new ones until false."""
        self.estop = bool(active)
        return self.end('estop', now_ns) if active else []

    def cloud_stamp_problem(self, stamp_ns: int, now_ns: int) -> Optional[str]:
        """Why a cloud with this header stamp cannot be an observation (None: it can).

        A stamp more than max_cloud_future_ns after the node's clock would count as "after the
        last keyframe" for every keyframe to come: refused.
        """
        if stamp_ns - now_ns > self.max_cloud_future_ns:
            return (
                f"header.stamp is {(stamp_ns - now_ns) * 1e-9:.3g} s after this node's clock "
                f'(at most '
                f'{self.max_cloud_future_ns * 1e-9:g} s ahead is accepted)'
            )
        return None

    def on_observation(self, observation: Any, stamp_ns: int) -> None:
        """Take a decoded voxel cloud and its header stamp."""
        self.observation, self.cloud_stamp_ns = observation, int(stamp_ns)

    def on_joint_state(self, drive_joint: float, now_ns: int) -> None:
        """Take the gripper's drive_joint (radians) from /joint_states, received at now_ns."""
        self.drive_joint, self.joint_stamp_ns = float(drive_joint), int(now_ns)

    def on_status(self, stamp: Tuple[int, int], status: int, now_ns: int) -> List[EpisodeEvent]:
        """Take a GoalStatus: the keyframe in flight finished when it is SUCCEEDED or ABORTED."""
        if self.phase is not Phase.WAIT_STATUS or stamp != self.pending:
            return []
        self.acknowledged = True
        if status not in FINAL_STATUSES:
            return []
        self.outcomes.append(FINAL_STATUSES[status])
        if FINAL_STATUSES[status] == 'SUCCEEDED' and self.pending_gripper_open is not None:
            self.commanded_open = self.pending_gripper_open  # (ABORTED: the gripper never moved)
        self.keyframe_index += 1
        self.finished_ns = int(now_ns)
        self.pending = None
        if self.keyframe_index >= self.episode_budget:
            return self.end('budget', now_ns)
        self.phase = Phase.WAIT_OBSERVATION
        return []

    # -- the worker's side --------------------------------------------------------------------
    def wants_observation(self) -> bool:
        """Return True while waiting for an observation: decoding clouds is only worth it then."""
        return self.phase is Phase.WAIT_OBSERVATION

    def waiting_for(self, now_ns: int) -> Optional[str]:
        """Why no inference can start now (None: one can)."""
        if self.phase is not Phase.WAIT_OBSERVATION:
            return f'not waiting for an observation ({self.phase.value})'
        if self.observation is None or self.cloud_stamp_ns <= self.finished_ns:
            age = (
                'none received'
                if self.cloud_stamp_ns < 0
                else f'the newest is {(now_ns - self.cloud_stamp_ns) * 1e-9:.1f} s old'
            )
            return (
                f'a voxel cloud stamped after the '
                f'{"episode start" if self.keyframe_index == 0 else "last keyframe"}'
                f' ({age})'
            )
        if self.drive_joint is None:
            return '/joint_states with drive_joint (none received)'
        age = now_ns - self.joint_stamp_ns
        if age > self.max_joint_state_age_ns:
            return f'recent /joint_states (the newest is {age * 1e-9:.1f} s old)'
        return None

    def take_job(self, now_ns: int) -> Optional[Job]:
        """Start an inference when everything it needs is there; else None."""
        if self.waiting_for(now_ns) is not None:
            return None
        self.phase = Phase.INFERRING
        return Job(
            self.episode,
            self.generation,
            self.keyframe_index,
            self.instruction,
            self.observation,
            self.cloud_stamp_ns,
            float(self.drive_joint),
            self.commanded_open,
        )

    def is_current(self, job: Job) -> bool:
        """Return False when the episode ended (estop, instruction) since the job started."""
        return self.phase is Phase.INFERRING and job.generation == self.generation

    def issued(
        self,
        job: Job,
        stamp: Tuple[int, int],
        now_ns: int,
        gripper_open: Optional[bool] = None,
    ) -> bool:
        """Mark the job's keyframe published with `stamp`; False (publish nothing) if cancelled.

        gripper_open: its gripper command, the proprio's gripper state once it SUCCEEDED.
        """
        if not self.is_current(job):
            return False
        self.pending_gripper_open = gripper_open
        self.phase = Phase.WAIT_STATUS
        self.pending = (int(stamp[0]), int(stamp[1]))
        self.sent_ns = self.resent_ns = int(now_ns)
        self.acknowledged, self.resends = False, 0
        self.issued_total += 1
        return True

    def due_resend(self, now_ns: int) -> bool:
        """Return True when the keyframe in flight should be published again (same stamp).

        That is when there was no status for it at all within resend_period_ns of its last
        publication. Counts the repeat.
        """
        if (
            self.phase is not Phase.WAIT_STATUS
            or self.acknowledged
            or self.resend_period_ns <= 0
            or now_ns - self.resent_ns < self.resend_period_ns
        ):
            return False
        self.resent_ns = int(now_ns)
        self.resends += 1
        return True

    def failed(self, job: Job, reason: str, now_ns: int) -> List[EpisodeEvent]:
        """Fail a job that could not give a keyframe: end its episode with an error (if current)."""
        if not self.is_current(job):
            return []
        return self.end(f'error: {reason}', now_ns)

    def check_timeouts(self, now_ns: int) -> List[EpisodeEvent]:
        """End the episode when the keyframe in flight got no final status in time."""
        if self.phase is Phase.WAIT_STATUS and now_ns - self.sent_ns > self.status_timeout_ns:
            return self.end(
                f'error: no SUCCEEDED/ABORTED for keyframe {self.keyframe_index} within '
                f'{self.status_timeout_ns * 1e-9:.0f} s',
                now_ns,
            )
        return []


__all__ = [
    'PolicyRunner',
    'Prediction',
    'EpisodeLoop',
    'EpisodeEvent',
    'Job',
    'Phase',
    'fold_batchnorm',
    'drive_joint_from_joint_state',
    'DRIVE_JOINT_MARGIN',
    'InputError',
    'MAX_DIAGNOSTIC_VALUE',
    'check_precision',
    'resolve_precision',
    'in_scene',
    'proprio_from_drive_joint',
    'voxelizer_mismatch',
    'axes_segments',
    'probability_colours',
    'PRECISIONS',
    'STATUS_SUCCEEDED',
    'STATUS_ABORTED',
]
