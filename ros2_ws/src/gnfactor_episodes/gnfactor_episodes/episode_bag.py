"""Episode bags: rosbag2 (MCAP, metadata version 9) demonstrations, written and read without ROS.

One bag directory per episode, written with the `rosbags` library from the raw CDR bytes rclpy
hands over (never deserialised). Layout of a bag directory `episode_<UTC>_<n>/`:

- `episode_<UTC>_<n>.mcap`: the MCAP file. Chunks are written (and flushed to the kernel) at most
  `chunk_period` seconds apart, so a recorder killed with SIGKILL loses at most that much.
- `metadata.yaml`: written only when the episode is closed (stop, full disk, shutdown) or by
  `recover_bag`; its `custom_data` holds the episode metadata, each value JSON-encoded.
- `episode.json`: only while the bag is open (and after a crash): the metadata so far, so that
  `recover_bag` can restore it. Removed at a clean close.
- `.reserve`: only while open: disk space held back so that a full disk still leaves room to
  close the bag; deleted when the disk fills up, and at close.

No rclpy here: the node (`record_node.py`) only feeds `EpisodeWriter.put`.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import queue
import shutil
import struct
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from io import BytesIO
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapWriter,
    PendingChunk,
    Schema,
    decompress,
    get_msgdef,
    get_qos,
    write_record,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)
from rosbags.typesys import Stores, get_typestore

# keyframe_event and the DEFAULT_* topics are re-exported (eb.keyframe_event, ...).
from .events import event_time_ns, keyframe_event, parse_keyframe_event  # noqa: F401
from .topics import DEFAULT_TOPIC_TYPES, DEFAULT_TRANSIENT_LOCAL, EVENT_TOPIC  # noqa: F401

BAG_VERSION = 9
SIDECAR = 'episode.json'
RESERVE = '.reserve'
SIDECAR_PERIOD = 0.2  # s: the longest episode.json lags the metadata under a flood
METADATA_KEYS = (
    'task',
    'variation',
    'instruction',
    'success',
    'seed',
    'camera_calibration',
    'robot_model',
    'operator_note',
)


_TYPESTORE = None


def typestore():
    """Return the rosbags ROS 2 Jazzy typestore (built once; building it takes ~0.1 s)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class EpisodeError(RuntimeError):
    """An episode bag cannot be written, recovered or read; the message says which and why."""


class BagNotClosedError(EpisodeError):
    """The bag has no metadata.yaml: its recorder was killed; `recover_bag` makes it readable."""


# ---------------------------------------------------------------------------------------------
# Names, metadata encoding, events


def new_episode_path(output_dir: str | os.PathLike, now: datetime | None = None) -> Path:
    """Return a fresh bag path `output_dir/episode_<UTC YYYYmmddTHHMMSS>_<n>` (not created).

    `n` counts up from 0 past any existing name, so an old bag (even an unclosed one left by a
    killed recorder) is never reused or overwritten.
    """
    now = now or datetime.now(timezone.utc)
    stamp = now.astimezone(timezone.utc).strftime('%Y%m%dT%H%M%S')
    out = Path(output_dir).expanduser()
    n = 0
    while (out / f'episode_{stamp}_{n}').exists():
        n += 1
    return out / f'episode_{stamp}_{n}'


def encode_custom_data(metadata: Mapping[str, Any]) -> dict[str, str]:
    """Bag custom_data (string -> string) from episode metadata: each value JSON-encoded."""
    return {str(k): json.dumps(v, sort_keys=True) for k, v in metadata.items()}


def decode_custom_data(custom: Mapping[str, str] | None) -> dict[str, Any]:
    """Episode metadata from bag custom_data; values that are not JSON stay plain strings."""
    out: dict[str, Any] = {}
    for k, v in (custom or {}).items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out


def parse_json_object(text: str, where: str) -> dict[str, Any]:
    """Parse a std_msgs/String payload that must be a JSON object; ValueError naming `where`."""
    try:
        value = json.loads(text)
    except ValueError as err:
        raise ValueError(f'{where}: data is not valid JSON ({err}): {text[:80]!r}') from None
    except RecursionError:
        raise ValueError(f'{where}: data is nested too deeply to parse') from None
    if not isinstance(value, dict):
        raise ValueError(f'{where}: data must be a JSON object, got {type(value).__name__}')
    return value


# /recorder/metadata bounds: one message, the keys of one episode, one string value.
MAX_METADATA_BYTES = 64 << 10
MAX_METADATA_KEYS = 256
MAX_METADATA_STRING = 4096
# Keys the recorder writes itself: a metadata message may not set them.
RESERVED_METADATA_KEYS = (
    'start_time_ns',
    'stop_time_ns',
    'message_counts',
    'complete',
    'reason',
    'recovered_message_counts',
)
_METADATA_TYPES: dict[str, tuple[type, ...]] = {
    'task': (str,),
    'instruction': (str,),
    'robot_model': (str,),
    'operator_note': (str,),
    'variation': (int,),
    'seed': (int,),
    'success': (bool,),
    'camera_calibration': (dict,),
}


class MetadataError(ValueError):
    """A refused /recorder/metadata message; `kind` is a short key for throttling its log lines.

    The kinds: size, json, keys, reserved, type, value (log lines are throttled per kind).
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _reject_constant(name: str) -> Any:
    raise ValueError(f'{name} is not a number JSON allows (values must be finite)')


def _check_metadata_value(value: Any, path: str, depth: int = 0) -> None:
    if depth > 16:
        raise ValueError(f'{path}: nested more than 16 levels')
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f'{path} is {value} (values must be finite)')
    if isinstance(value, str) and len(value) > MAX_METADATA_STRING:
        raise ValueError(
            f'{path} is a string of {len(value)} characters (at most {MAX_METADATA_STRING})'
        )
    if isinstance(value, dict):
        for k, v in value.items():
            _check_metadata_value(v, f'{path}.{k}', depth + 1)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_metadata_value(v, f'{path}[{i}]', depth + 1)


def parse_metadata(text: str, where: str = '/recorder/metadata') -> dict[str, Any]:
    """Episode metadata from a /recorder/metadata payload, checked; ValueError saying what is wrong.

    A JSON object of at most MAX_METADATA_BYTES (UTF-8) and MAX_METADATA_KEYS keys; no NaN or
    infinite numbers, strings of at most MAX_METADATA_STRING characters, at most 16 levels deep;
    none of the keys the recorder writes itself (RESERVED_METADATA_KEYS); the standard keys of
    the right type: task, instruction, robot_model, operator_note strings, variation and seed
    integers >= 0, success a boolean, camera_calibration an object.
    """
    size = len(text.encode('utf-8', 'replace'))
    if size > MAX_METADATA_BYTES:
        raise MetadataError(
            'size', f'{where}: data is {size} bytes, more than {MAX_METADATA_BYTES}'
        )
    try:
        value = json.loads(text, parse_constant=_reject_constant)
    except ValueError as err:
        kind = 'value' if 'JSON allows' in str(err) else 'json'
        raise MetadataError(
            kind, f'{where}: data is not valid JSON ({err}): {text[:80]!r}'
        ) from None
    except RecursionError:
        raise MetadataError('json', f'{where}: data is nested too deeply to parse') from None
    if not isinstance(value, dict):
        raise MetadataError(
            'json', f'{where}: data must be a JSON object, got {type(value).__name__}'
        )
    if len(value) > MAX_METADATA_KEYS:
        raise MetadataError('keys', f'{where}: {len(value)} keys, more than {MAX_METADATA_KEYS}')
    reserved = sorted(set(value) & set(RESERVED_METADATA_KEYS))
    if reserved:
        raise MetadataError(
            'reserved', f'{where}: keys {reserved} are written by the recorder itself'
        )
    for key, v in value.items():
        types = _METADATA_TYPES.get(key)
        if types is not None and (
            not isinstance(v, types) or (bool not in types and isinstance(v, bool))
        ):
            raise MetadataError(
                'type',
                f'{where}: {key} must be {" or ".join(t.__name__ for t in types)}, '
                f'got {type(v).__name__} {v!r:.80}',
            )
        if key in ('variation', 'seed') and v < 0:
            raise MetadataError('value', f'{where}: {key} must be >= 0, got {v}')
        try:
            _check_metadata_value(v, f'{where}: {key}')
        except RecursionError:
            raise MetadataError('value', f'{where}: {key} is nested too deeply') from None
        except ValueError as err:
            raise MetadataError('value', str(err)) from None
    return value


def string_from_cdr(data: bytes) -> str:
    """Return the `data` field of a CDR-serialised std_msgs/msg/String."""
    return typestore().deserialize_cdr(data, 'std_msgs/msg/String').data


def camera_intrinsics_from_cdr(data: bytes) -> dict[str, Any]:
    """Intrinsics of a CDR-serialised sensor_msgs/msg/CameraInfo (pixels; frame = its frame_id).

    Raises ValueError when d, k or p hold a NaN or infinite value (not valid episode metadata).
    """
    msg = typestore().deserialize_cdr(data, 'sensor_msgs/msg/CameraInfo')
    for name in ('d', 'k', 'p'):
        values = [float(x) for x in getattr(msg, name)]
        if not all(math.isfinite(x) for x in values):
            raise ValueError(f'CameraInfo.{name} holds a NaN or infinite value: {values}')
    return {
        'frame_id': msg.header.frame_id,
        'width': int(msg.width),
        'height': int(msg.height),
        'distortion_model': msg.distortion_model,
        'd': [float(x) for x in msg.d],
        'k': [float(x) for x in msg.k],
        'p': [float(x) for x in msg.p],
    }


def qos_profile(transient_local: bool, best_effort: bool = False, depth: int = 10) -> Qos:
    """Return the offered QoS to store for a topic (`ros2 bag play` re-latches transient-local)."""
    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.BEST_EFFORT if best_effort else QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


def free_bytes(path: str | os.PathLike) -> int:
    """Bytes available to this user on the file system holding `path`."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def check_output_dir(output_dir: str | os.PathLike) -> Path:
    """Create `output_dir` (and its parents) if needed and check that files can be made there.

    Returns the directory; raises EpisodeError saying why not (a path that is a file, a parent
    that is a file, no permission, a read-only or full file system).
    """
    out = Path(output_dir).expanduser()
    if not str(output_dir):
        raise EpisodeError('output_dir is empty')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise EpisodeError(f'output_dir {out} exists but is not a directory') from None
    except NotADirectoryError:
        blocker = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
        raise EpisodeError(
            f'output_dir {out} cannot be created: '
            f'{blocker if blocker else "a parent"} is a file, not a directory'
        ) from None
    except OSError as err:
        raise EpisodeError(f'output_dir {out} cannot be created: {err.strerror or err}') from None
    try:
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as err:
        raise EpisodeError(f'output_dir {out} is not writable: {err.strerror or err}') from None
    return out


def _write_json_atomic(path: Path, value: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(value, indent=1, sort_keys=True))
    tmp.replace(path)


def _mcap_path(bag: Path) -> Path:
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise EpisodeError(f'{bag}: expected one .mcap file, found {len(files)}')
    return files[0]


def _try_lock(path: Path):
    """Lock `path` exclusively (flock, released by the kernel when the process dies); fd or None."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


# ---------------------------------------------------------------------------------------------
# Writing


@dataclass
class EpisodeResult:
    """How an episode ended: bag path, complete flag, reason when incomplete, counts per topic."""

    path: Path
    complete: bool
    reason: str
    counts: dict[str, dict[str, int]]
    discarded: bool = False

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (the stop service returns it)."""
        return {
            'path': str(self.path),
            'complete': self.complete,
            'reason': self.reason,
            'discarded': self.discarded,
            'topics': self.counts,
        }


_STOP = object()


@dataclass
class _TopicStats:
    received: int = 0
    written: int = 0
    dropped: int = 0


class EpisodeWriter:
    """One episode bag. `put` is called by subscription callbacks; a writer thread does the I/O.

    Thread model: any thread may call `put`, `add_topic`, `update_metadata`; only the writer
    thread touches the rosbags Writer and the files. Times are nanoseconds (receive time).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        compression: str = 'none',
        chunk_period: float = 1.0,
        min_free_bytes: int = 256 << 20,
        reserve_bytes: int = 8 << 20,
        max_queue_bytes: int = 1 << 30,
        metadata: Mapping[str, Any] | None = None,
        on_finished: Callable[[EpisodeResult], None] | None = None,
    ) -> None:
        """Prepare (not open) the bag at `path`; compression 'none' or 'zstd' (MCAP chunks)."""
        if compression not in ('none', 'zstd'):
            raise ValueError(f"compression must be 'none' or 'zstd', got {compression!r}")
        self.path = Path(path)
        self.compression = compression
        self.chunk_period = float(chunk_period)
        self.min_free_bytes = int(min_free_bytes)
        self.reserve_bytes = int(reserve_bytes)
        self.max_queue_bytes = int(max_queue_bytes)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.on_finished = on_finished
        self.stats: dict[str, _TopicStats] = defaultdict(_TopicStats)
        self.bytes_written = 0
        self.result: EpisodeResult | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._accepting = False
        self._discard = False
        self._stop_reason = ''
        self._writer: Writer | None = None
        self._lock_fd: int | None = None
        self._connections: dict[str, Connection] = {}
        self._thread: threading.Thread | None = None
        self.start_ns = 0
        # The caller's clock (e.g. /clock sim time) when start() was given start_ns: stop times
        # then come from that clock too (the stop call's stop_ns, else the last message time).
        self._external_clock = False
        self._last_t_ns = 0
        self._stop_ns: int | None = None

    # -- caller side --------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        """True while messages are accepted (between start and stop/discard/failure)."""
        return self._accepting

    @property
    def queued_bytes(self) -> int:
        """Bytes received but not yet written."""
        return self._queued_bytes

    def start(self, topics: Mapping[str, tuple[str, Qos]], start_ns: int | None = None) -> None:
        """Create and open the bag with connections for `topics` (topic -> (type, offered QoS)).

        Raises EpisodeError (path exists, too little free space, not writable).
        """
        parent = check_output_dir(self.path.parent)
        try:
            free = free_bytes(parent)
        except OSError as err:
            raise EpisodeError(
                f'{parent}: cannot read its free space: {err.strerror or err}'
            ) from None
        if free < self.min_free_bytes + self.reserve_bytes:
            raise EpisodeError(
                f'{parent}: only {free >> 20} MiB free, need min_free_bytes '
                f'({self.min_free_bytes >> 20} MiB) + reserve'
            )
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._external_clock = start_ns is not None
        self.metadata.setdefault('start_time_ns', self.start_ns)
        try:
            writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            if self.compression == 'zstd':
                # Chunk compression inside the MCAP file: what `ros2 bag` reads natively.
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except Exception as err:  # WriterError (exists) or OSError
            raise EpisodeError(f'cannot create bag {self.path}: {err}') from err
        self._writer = writer
        self._lock_fd = _try_lock(writer.storage.path)
        try:
            with open(self.path / RESERVE, 'wb') as f:
                f.truncate(0)
                f.write(b'\0' * self.reserve_bytes)  # real blocks, not a sparse file
            _write_json_atomic(self.path / SIDECAR, self._sidecar())
            for topic, (msgtype, qos) in topics.items():
                self._add_connection(topic, msgtype, qos)
        except Exception as err:
            self._teardown_files()
            raise EpisodeError(f'cannot start bag {self.path}: {err}') from err
        self._accepting = True
        self._thread = threading.Thread(target=self._run, name='episode-writer', daemon=True)
        self._thread.start()

    def add_topic(self, topic: str, msgtype: str, qos: Qos) -> None:
        """Add a topic while recording (e.g. its type was discovered late)."""
        self._queue.put(('conn', topic, msgtype, qos))

    def put(self, topic: str, t_ns: int, data: bytes) -> bool:
        """Queue one raw CDR message received at `t_ns`; False if not recording or queue full.

        A message received before the episode's start (t_ns < start_ns) is no part of it: it is
        left out (True, not counted). A subscriber thread can read its receive time, then lose
        the CPU while start() runs, and only then hand the message over.
        """
        stats = self.stats[topic]
        if not self._accepting:
            return False
        if int(t_ns) < self.start_ns:
            return True
        stats.received += 1
        with self._lock:
            if self._queued_bytes + len(data) > self.max_queue_bytes:
                stats.dropped += 1
                return False
            self._queued_bytes += len(data)
            self._last_t_ns = max(self._last_t_ns, int(t_ns))
        self._queue.put(('msg', topic, t_ns, data))
        return True

    def update_metadata(self, values: Mapping[str, Any]) -> None:
        """Merge `values` into the episode metadata.

        Saved in episode.json at once (within SIDECAR_PERIOD under a flood), in the bag at close.
        """
        self._queue.put(('meta', dict(values)))

    def stop(
        self, reason: str = '', timeout: float = 60.0, stop_ns: int | None = None
    ) -> EpisodeResult:
        """Write everything received so far, close the bag, return the result.

        A non-empty `reason` marks the episode incomplete (e.g. recorder shut down mid-episode).
        `stop_ns`: the stop time on the clock start() was given (metadata stop_time_ns).
        """
        if stop_ns is not None:
            self._stop_ns = int(stop_ns)
        return self._finish(reason=reason, discard=False, timeout=timeout)

    def discard(self, timeout: float = 60.0) -> EpisodeResult:
        """Stop and delete the bag directory: nothing is left behind."""
        return self._finish(reason='discarded', discard=True, timeout=timeout)

    def _finish(self, reason: str, discard: bool, timeout: float) -> EpisodeResult:
        if self._thread is None:
            raise EpisodeError(f'episode {self.path} was never started')
        if self._accepting:
            self._accepting = False
            self._stop_reason = reason
            self._discard = discard
            self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise EpisodeError(f'writer of {self.path} did not finish within {timeout} s')
        assert self.result is not None
        return self.result

    # -- writer thread ------------------------------------------------------------------------
    def _sidecar(self) -> dict[str, Any]:
        return {
            **self.metadata,
            'complete': False,
            'reason': 'the recorder did not close the bag (killed or crashed); recovered up '
            'to its last complete chunk',
        }

    def _add_connection(self, topic: str, msgtype: str, qos: Qos) -> None:
        if topic in self._connections:
            return
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore(), offered_qos_profiles=[qos]
        )
        self.stats[topic]  # listed in the counts even with no message

    def _run(self) -> None:
        failure = ''
        storage = self._writer.storage
        last_chunk_close = time.monotonic()
        next_disk_check = 0.0
        n_chunks = 0
        sidecar_dirty, last_sidecar = False, 0.0
        try:
            while True:
                try:
                    item = self._queue.get(timeout=0.05)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None and not self._discard:
                    kind = item[0]
                    if kind == 'msg':
                        _, topic, t_ns, data = item
                        with self._lock:
                            self._queued_bytes -= len(data)
                        self._writer.write(self._connections[topic], t_ns, data)
                        self.stats[topic].written += 1
                        self.bytes_written += len(data)
                    elif kind == 'conn':
                        self._add_connection(*item[1:])
                    elif kind == 'meta':
                        self.metadata.update(item[1])
                        sidecar_dirty = True
                now = time.monotonic()
                # episode.json follows the metadata at once when the queue is idle, at most
                # every SIDECAR_PERIOD under a flood of metadata messages (the queue keeps up).
                if sidecar_dirty and (self._queue.empty() or now - last_sidecar >= SIDECAR_PERIOD):
                    _write_json_atomic(self.path / SIDECAR, self._sidecar())
                    sidecar_dirty, last_sidecar = False, now
                # rosbags closes a chunk every 1 MiB; close it by time too, so a kill loses
                # at most chunk_period of data, and flush so the chunk reaches the kernel.
                if storage.chunk.msgs and now - last_chunk_close > self.chunk_period:
                    storage.close_chunk()
                if len(storage.chunks) != n_chunks:
                    storage.bio.flush()
                    n_chunks = len(storage.chunks)
                    last_chunk_close = now
                if now >= next_disk_check:
                    next_disk_check = now + 0.5
                    free = free_bytes(self.path)
                    if free < self.min_free_bytes:
                        failure = (
                            f'disk nearly full: {free >> 20} MiB free on the file system '
                            f'of {self.path} < min_free_bytes '
                            f'({self.min_free_bytes >> 20} MiB); episode stopped'
                        )
                        break
        except OSError as err:
            failure = (
                f'disk write failed ({errno.errorcode.get(err.errno, err.errno)}: '
                f'{err.strerror}) writing {self.path}; episode stopped, messages after '
                f'the last complete chunk are lost'
            )
        except Exception as err:  # never die silently: end the episode, say why
            failure = f'recorder error writing {self.path}: {type(err).__name__}: {err}'
        self._accepting = False
        self._drain_queue()
        if self._discard:
            self._teardown_files()
            shutil.rmtree(self.path, ignore_errors=True)
            result = EpisodeResult(self.path, False, 'discarded', self._counts(), discarded=True)
        elif failure:
            result = self._close_failed(failure)
        else:
            result = self._close(self._stop_reason)
        self.result = result
        if self.on_finished:
            self.on_finished(result)

    def _drain_queue(self) -> None:
        """Empty the queue (after a failure, a discard or past the stop marker)."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not _STOP and item[0] == 'msg':
                self.stats[item[1]].dropped += 1
                with self._lock:
                    self._queued_bytes -= len(item[3])

    def _counts(self) -> dict[str, dict[str, int]]:
        return {
            t: {'received': s.received, 'written': s.written, 'dropped': s.dropped}
            for t, s in sorted(self.stats.items())
        }

    def _final_metadata(self, complete: bool, reason: str) -> dict[str, Any]:
        counts = self._counts()
        dropped = sum(c['dropped'] for c in counts.values())
        if complete and dropped:
            complete, reason = (
                False,
                f'{dropped} messages dropped (writer queue over max_queue_bytes)',
            )
        if self._stop_ns is not None:
            stop_ns = self._stop_ns
        elif self._external_clock:  # a stop from inside (full disk): the last message time
            stop_ns = max(self.start_ns, self._last_t_ns)
        else:
            stop_ns = time.time_ns()
        meta = {
            **self.metadata,
            'stop_time_ns': stop_ns,
            'message_counts': counts,
            'complete': complete,
        }
        if not complete:
            meta['reason'] = reason
        return meta

    def _close(self, reason: str) -> EpisodeResult:
        meta = self._final_metadata(not reason, reason)
        try:
            for k, v in encode_custom_data(meta).items():
                self._writer.set_custom_data(k, v)
            self._writer.close()
        except OSError as err:
            return self._close_failed(
                f'disk write failed while closing {self.path} ({err.strerror})'
            )
        self._teardown_files()
        return EpisodeResult(self.path, meta['complete'], meta.get('reason', ''), self._counts())

    def _close_failed(self, reason: str) -> EpisodeResult:
        """Close after a write error: drop the unwritten tail and finish the bag as incomplete."""
        storage = self._writer.storage if self._writer else None
        if storage is not None:
            try:
                storage.bio.close()  # may fail flushing its buffer: the fd is closed anyway
            except OSError:
                pass
            self._writer.storage = None
        (self.path / RESERVE).unlink(missing_ok=True)  # frees room for the summary
        meta = self._final_metadata(False, reason)
        try:
            recover_bag(self.path, metadata=meta, _lock_held=True)
        except (OSError, EpisodeError) as err:
            reason += (
                f'; the bag could not be closed ({err}): run recover_bag() when there is space'
            )
        self._teardown_files(keep_sidecar=not (self.path / 'metadata.yaml').exists())
        return EpisodeResult(self.path, False, reason, self._counts())

    def _teardown_files(self, keep_sidecar: bool = False) -> None:
        for name in (RESERVE, *(() if keep_sidecar else (SIDECAR,))):
            (self.path / name).unlink(missing_ok=True)
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


# ---------------------------------------------------------------------------------------------
# Recovery of a bag whose recorder died (no summary, no metadata.yaml)

_MAGIC = b'\x89MCAP0\r\n'
_OP_CHUNK, _OP_MESSAGE_INDEX = 0x06, 0x07
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05


@dataclass
class _Chunk:
    start: int
    length: int
    t0: int
    t1: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    index: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # cid -> (t, offset)
    index_offsets: dict[int, int] = field(default_factory=dict)  # cid -> file offset
    index_length: int = 0
    needs_index: bool = False  # its message index records were cut off: write new ones


def _parse_chunk(start: int, body: bytes, schemas: dict, channels: dict) -> _Chunk:
    t0, t1, usize, crc = struct.unpack_from('<QQQI', body, 0)
    (clen,) = struct.unpack_from('<I', body, 28)
    compression = body[32 : 32 + clen].decode()
    (csize,) = struct.unpack_from('<Q', body, 32 + clen)
    data = decompress(body[40 + clen : 40 + clen + csize], compression, usize, crc)
    chunk = _Chunk(start, 9 + len(body), t0, t1, compression, csize, usize)
    pos = 0
    while pos < len(data):
        op = data[pos]
        (size,) = struct.unpack_from('<Q', data, pos + 1)
        rec = data[pos + 9 : pos + 9 + size]
        if op == _OP_SCHEMA:
            (sid,) = struct.unpack_from('<H', rec, 0)
            fields, p = [], 2
            for _ in range(3):
                (n,) = struct.unpack_from('<I', rec, p)
                fields.append(rec[p + 4 : p + 4 + n].decode())
                p += 4 + n
            schemas[sid] = Schema(sid, *fields)
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from('<HH', rec, 0)
            p, strs = 4, []
            for _ in range(2):
                (n,) = struct.unpack_from('<I', rec, p)
                strs.append(rec[p + 4 : p + 4 + n].decode())
                p += 4 + n
            (n,) = struct.unpack_from('<I', rec, p)
            channels[cid] = (sid, strs[0], strs[1], rec[p + 4 : p + 4 + n])
        elif op == _OP_MESSAGE:
            cid, _, t_log = struct.unpack_from('<HIQ', rec, 0)
            chunk.index.setdefault(cid, []).append((t_log, pos))
        pos += 9 + size
    return chunk


def _scan_mcap(f) -> tuple[list[_Chunk], dict, dict, int]:
    """Complete chunks (with their message indexes) from the start; and where the good data ends."""
    if f.read(8) != _MAGIC:
        raise EpisodeError('not an MCAP file (bad magic)')
    head = f.read(9)
    if len(head) < 9 or head[0] != 0x01:
        raise EpisodeError('MCAP header record missing')
    f.seek(struct.unpack_from('<Q', head, 1)[0], 1)
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple] = {}
    chunks: list[_Chunk] = []
    good_end = f.tell()
    while True:
        start = f.tell()
        head = f.read(9)
        if len(head) < 9:
            break
        op, size = head[0], struct.unpack_from('<Q', head, 1)[0]
        if op == _OP_CHUNK:
            body = f.read(size)
            if len(body) < size:
                break  # the chunk being written when the recorder died
            try:
                chunk = _parse_chunk(start, body, schemas, channels)
            except Exception:  # corrupt tail: keep what came before
                break
            chunks.append(chunk)
            good_end = f.tell()
        elif op == _OP_MESSAGE_INDEX and chunks:
            body = f.read(size)
            if len(body) < size:
                break
            (cid,) = struct.unpack_from('<H', body, 0)
            last = chunks[-1]
            last.index_offsets[cid] = start
            last.index_length += 9 + size
            if set(last.index_offsets) == set(last.index):
                good_end = f.tell()
        else:
            break  # summary section of a closed file (or garbage): rewritten below
    if chunks and set(chunks[-1].index_offsets) != set(chunks[-1].index):
        chunks[-1].index_offsets, chunks[-1].index_length = {}, 0
        chunks[-1].needs_index = True
        good_end = chunks[-1].start + chunks[-1].length
    return chunks, schemas, channels, good_end


def _chunk_index_record(c: _Chunk) -> BytesIO:
    """Return the Chunk Index record body (as rosbags' McapWriter.close_chunk builds it)."""
    rec = BytesIO()
    write_uint64(rec, c.t0)
    write_uint64(rec, c.t1)
    write_uint64(rec, c.start)
    write_uint64(rec, c.length)
    write_uint32(rec, len(c.index_offsets) * 10)
    for cid, offset in c.index_offsets.items():
        write_uint16(rec, cid)
        write_uint64(rec, offset)
    write_uint64(rec, c.index_length)
    write_string(rec, c.compression)
    write_uint64(rec, c.compressed_size)
    write_uint64(rec, c.uncompressed_size)
    return rec


def recover_bag(
    bag_path: str | os.PathLike, metadata: Mapping[str, Any] | None = None, _lock_held: bool = False
) -> dict[str, Any]:
    """Make an unclosed episode bag readable again (by rosbags, `ros2 bag info` / `play`).

    Keeps every complete chunk, drops the partial tail, rewrites the MCAP summary and footer
    in place and writes metadata.yaml. The custom data is episode.json (left by the recorder)
    updated with `metadata`, `complete: false` unless given, and the recovered message counts.
    Refuses a bag whose recorder is still running (it holds a lock). Returns the metadata.
    """
    bag = Path(bag_path)
    mcap = _mcap_path(bag)
    fd = None if _lock_held else _try_lock(mcap)
    if fd is None and not _lock_held:
        raise EpisodeError(f'{bag} is being written by a running recorder')
    try:
        with open(mcap, 'r+b') as f:
            chunks, schemas, channels, good_end = _scan_mcap(f)
            f.seek(good_end)
            f.truncate()
            for c in chunks:  # a last chunk whose message index was cut off gets a new one
                if c.needs_index:
                    for cid, entries in c.index.items():
                        c.index_offsets[cid] = f.tell()
                        rec = BytesIO()
                        write_uint16(rec, cid)
                        write_uint32(rec, len(entries) * 16)
                        for t, off in entries:
                            write_uint64(rec, t)
                            write_uint64(rec, off)
                        write_record(f, _OP_MESSAGE_INDEX, rec)
                    c.index_length = f.tell() - (c.start + c.length)
            counts = {cid: sum(len(c.index.get(cid, ())) for c in chunks) for cid in channels}
            sidecar = bag / SIDECAR
            meta: dict[str, Any] = {}
            if (bag / 'metadata.yaml').exists():  # re-closing a closed bag keeps its metadata
                meta.update(read_episode_metadata(bag))
            if sidecar.exists():
                try:
                    meta.update(json.loads(sidecar.read_text()))
                except ValueError:
                    pass
            meta.update(metadata or {})
            meta.setdefault('complete', False)
            if not meta['complete']:
                meta.setdefault('reason', 'recovered after the recorder died')
            meta['recovered_message_counts'] = {channels[c][1]: n for c, n in counts.items()}
            _finish_summary(bag, mcap, f, chunks, schemas, channels, counts, meta)
    finally:
        if fd is not None:
            os.close(fd)
    sidecar = bag / SIDECAR
    sidecar.unlink(missing_ok=True)
    (bag / RESERVE).unlink(missing_ok=True)
    return meta


def _finish_summary(
    bag: Path,
    mcap: Path,
    f,
    chunks: list[_Chunk],
    schemas: dict,
    channels: dict,
    counts: dict[int, int],
    meta: dict[str, Any],
) -> None:
    """Write summary, footer and metadata.yaml with rosbags' own closing code (same format)."""
    storage = McapWriter.__new__(McapWriter)
    storage.path, storage.bio = mcap, f
    storage.schemas = [schemas[k] for k in sorted(schemas)]
    storage.chunks = [_chunk_index_record(c) for c in chunks]
    storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
    storage.channel_stats = dict(counts)
    times = [t for c in chunks for e in c.index.values() for t, _ in e]
    storage.message_start_time = min(times, default=0)
    storage.message_end_time = max(times, default=0)
    writer = Writer.__new__(Writer)
    writer.path, writer.metapath = bag, bag / 'metadata.yaml'
    writer.version, writer.storage_plugin = BAG_VERSION, StoragePlugin.MCAP
    writer.compression_mode, writer.compression_format = CompressionMode.NONE, ''
    writer.storage = storage
    writer.connections, writer.counts = [], {}
    storage.channels = []
    ts = typestore()
    for cid in sorted(channels):
        sid, topic, encoding, md = channels[cid]
        msgtype = schemas[sid].name
        storage.channels.append(Channel(cid, msgtype, topic, encoding, md))
        try:
            digest = ts.hash_rihs01(msgtype)
        except Exception:  # a type the Jazzy store does not know
            digest = ''
        writer.connections.append(
            Connection(
                cid,
                topic,
                msgtype,
                get_msgdef(schemas[sid]),
                digest,
                counts[cid],
                ConnectionExtRosbag2(encoding, get_qos(md)),
                writer,
            )
        )
        writer.counts[cid] = counts[cid]
    writer.custom_data = encode_custom_data(meta)
    writer.added_types = {s.name for s in storage.schemas}
    writer.min_timestamp = storage.message_start_time if times else 2**63 - 1
    writer.max_timestamp = storage.message_end_time
    # rosbags closes the file object it writes to; `f` is ours and is closed by `with` anyway.
    writer.close()


def unclosed_bags(output_dir: str | os.PathLike) -> list[Path]:
    """Episode bag directories under `output_dir` without metadata.yaml and with no live writer."""
    out = []
    for d in sorted(Path(output_dir).expanduser().glob('episode_*')):
        if not d.is_dir() or (d / 'metadata.yaml').exists():
            continue
        try:
            fd = _try_lock(_mcap_path(d))
        except (EpisodeError, OSError):
            continue
        if fd is not None:
            os.close(fd)
            out.append(d)
    return out


# ---------------------------------------------------------------------------------------------
# Reading (training uses these; no ROS needed)


def _check_closed(bag: Path) -> None:
    if not (bag / 'metadata.yaml').exists():
        if bag.is_dir() and list(bag.glob('*.mcap')):
            raise BagNotClosedError(
                f'{bag} was not closed (its recorder was killed?): '
                f'run recover_bag({str(bag)!r}) first'
            )
        raise EpisodeError(f'{bag} is not an episode bag (no metadata.yaml)')


def read_episode_metadata(bag_path: str | os.PathLike) -> dict[str, Any]:
    """Read the episode metadata of a bag.

    The metadata: task, variation, instruction, success, seed, camera_calibration, robot_model,
    operator_note, start/stop_time_ns, message_counts, complete, reason.

    Reads metadata.yaml only (plain YAML, no ROS). Raises BagNotClosedError for an unclosed bag.
    """
    import yaml

    bag = Path(bag_path)
    _check_closed(bag)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return decode_custom_data(info.get('custom_data'))


def bag_fingerprint(bag_path: str | os.PathLike) -> str:
    """Return a short fingerprint of a closed bag's content, '' for a bag not closed.

    A hash of metadata.yaml (start time, message counts, the episode's metadata with its
    random episode_id) and the names and sizes of the bag's files: it changes when the bag is
    recorded again or rewritten, and is read in milliseconds, without the messages.
    """
    bag = Path(bag_path)
    try:
        h = hashlib.sha256((bag / 'metadata.yaml').read_bytes())
        for f in sorted(p for p in bag.iterdir() if p.is_file() and p.name != 'metadata.yaml'):
            h.update(f'|{f.name}:{f.stat().st_size}'.encode())
    except OSError:
        return ''
    return h.hexdigest()[:16]


@dataclass
class EpisodeMessage:
    """One recorded message: topic, type, receive time (ns since epoch), raw CDR, and `msg`."""

    topic: str
    msgtype: str
    t_ns: int
    raw: bytes
    _msg: Any = None

    @property
    def msg(self) -> Any:
        """The message deserialised with the rosbags Jazzy typestore (lazily)."""
        if self._msg is None:
            self._msg = typestore().deserialize_cdr(self.raw, self.msgtype)
        return self._msg


def read_episode(
    bag_path: str | os.PathLike, topics: list[str] | None = None
) -> Iterator[EpisodeMessage]:
    """Messages of an episode bag in receive-time order, optionally only `topics`."""
    bag = Path(bag_path)
    _check_closed(bag)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield EpisodeMessage(conn.topic, conn.msgtype, t_ns, bytes(raw))


def keyframe_marks(
    bag_path: str | os.PathLike, topic: str = EVENT_TOPIC
) -> list[tuple[int, dict[str, Any]]]:
    """Return the (time ns, event dict) of each keyframe mark on the episode-event topic, by time.

    The time is the event's own `time` where it has one (events.keyframe_event), else its
    receive time: under load a recorder received all of an episode's marks together at its end.
    """
    marks = []
    for m in read_episode(bag_path, [topic]):
        event = parse_keyframe_event(m.msg.data)  # None: malformed or another event
        if event is not None:
            t = event_time_ns(event)
            marks.append((m.t_ns if t is None else t, event))
    return sorted(marks, key=lambda mark: mark[0])


def keyframe_view_count(bag_path: str | os.PathLike) -> int:
    """Return how many ring views of keyframe sets (not observation sets) a bag holds.

    Counted on the ring views' camera_info (frame_id nerf_view_<k>; topics.py).
    """
    from .topics import KEYFRAME_SET_PREFIX, NERF_CAMERA_INFO_TOPIC

    return sum(
        m.msg.header.frame_id.startswith(KEYFRAME_SET_PREFIX)
        for m in read_episode(bag_path, [NERF_CAMERA_INFO_TOPIC])
    )


def is_known_type(msgtype: str) -> bool:
    """Return True if the Jazzy typestore knows `msgtype` (to write its schema into the bag)."""
    return msgtype in typestore().fielddefs
