"""Where controller samples come from: a VIVE controller through OpenVR, or a replay file.

Both implement the same small interface (`read`, `pulse`, `close`) so the very same teleop
pipeline runs in the kitchen and in tests or the sim. No ROS here.

Replay files are CSV with a header: t (s from start), x, y, z (m, VR standing frame),
qx, qy, qz, qw, valid, connected, grip, trigger (0..1), keyframe, episode.
"""

from __future__ import annotations

import csv
import time
from collections import deque
from pathlib import Path
from typing import Iterable, Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from .teleop_mapping import ControllerSample

REPLAY_FIELDS = (
    't',
    'x',
    'y',
    'z',
    'qx',
    'qy',
    'qz',
    'qw',
    'valid',
    'connected',
    'grip',
    'trigger',
    'keyframe',
    'episode',
)


class ControllerDevice(Protocol):
    """A 6-DoF controller with buttons and a haptic actuator."""

    def read(self) -> ControllerSample:
        """Return the latest sample (pose in the VR standing frame, y up, metres)."""

    def pulse(self, seconds: float) -> None:
        """Give a haptic pulse of about `seconds` (ignored where there is no actuator)."""

    def close(self) -> None:
        """Release the device."""


class ReplayDevice:
    """Replays a recorded controller trajectory in real time (loops if `loop`)."""

    def __init__(self, path: str | Path, loop: bool = False, clock=time.monotonic) -> None:
        self.samples = load_replay(path)
        if not self.samples:
            raise ValueError(f'replay file {path} has no samples')
        self.loop = loop
        self._clock = clock
        self._start = clock()
        self._times = np.array([s.time for s in self.samples])
        self._last_index = -1
        self.pulses: deque[float] = deque(maxlen=1000)  # the latest, for tests and logs

    @property
    def duration(self) -> float:
        """Seconds from the first sample to the last."""
        return float(self._times[-1] - self._times[0])

    @property
    def finished(self) -> bool:
        """True once a non-looping replay has passed its last sample."""
        return not self.loop and self._clock() - self._start > self.duration

    def read(self) -> ControllerSample:
        """Return the sample recorded at the current replay time (the last one after the end)."""
        t = self._clock() - self._start + self._times[0]
        if self.loop and self.duration > 0:
            t = self._times[0] + (t - self._times[0]) % self.duration
        i = max(0, int(np.searchsorted(self._times, t, side='right')) - 1)
        s = self.samples[i]
        # A button pressed at any sample since the last read counts as pressed now, as a
        # real controller's latched press would: a late read must not skip a short press.
        since = self.samples[min(self._last_index + 1, i) : i + 1] if i > self._last_index else [s]
        self._last_index = i
        return ControllerSample(
            t,
            s.pose.copy(),
            s.valid,
            s.connected,
            s.grip,
            s.trigger,
            any(x.keyframe_button for x in since),
            any(x.episode_button for x in since),
        )

    def restart(self) -> None:
        """Start the replay again from its first sample, now."""
        self._start = self._clock()
        self._last_index = -1

    def pulse(self, seconds: float) -> None:
        """Record the pulse (a replay has no actuator)."""
        self.pulses.append(seconds)

    def close(self) -> None:
        """Nothing to release."""


def load_replay(path: str | Path) -> list[ControllerSample]:
    """Read a replay CSV; ValueError naming the file and row on malformed content."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'replay file {path} does not exist')
    samples = []
    with path.open(newline='') as f:
        reader = csv.DictReader(f)
        missing = set(REPLAY_FIELDS) - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f'replay file {path} lacks columns {sorted(missing)}')
        for row_number, row in enumerate(reader, start=2):
            try:
                values = {k: float(row[k]) for k in REPLAY_FIELDS}
            except (TypeError, ValueError) as exc:
                raise ValueError(f'{path}:{row_number}: {exc}') from exc
            pose = np.eye(4)
            q = np.array([values['qx'], values['qy'], values['qz'], values['qw']])
            if np.all(np.isfinite(q)) and np.linalg.norm(q) > 1e-9:
                pose[:3, :3] = Rotation.from_quat(q).as_matrix()
            else:
                pose[:3, :3] = np.nan  # kept: the mapper must see and refuse it
            pose[:3, 3] = [values['x'], values['y'], values['z']]
            samples.append(
                ControllerSample(
                    values['t'],
                    pose,
                    bool(values['valid']),
                    bool(values['connected']),
                    bool(values['grip']),
                    values['trigger'],
                    bool(values['keyframe']),
                    bool(values['episode']),
                )
            )
    return samples


def save_replay(path: str | Path, samples: Iterable[ControllerSample]) -> None:
    """Write samples as a replay CSV (the inverse of load_replay)."""
    with Path(path).open('w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(REPLAY_FIELDS)
        for s in samples:
            q = (
                Rotation.from_matrix(s.pose[:3, :3]).as_quat()
                if np.all(np.isfinite(s.pose[:3, :3]))
                else [np.nan] * 4
            )
            writer.writerow(
                [
                    s.time,
                    *s.pose[:3, 3],
                    *q,
                    int(s.valid),
                    int(s.connected),
                    int(s.grip),
                    s.trigger,
                    int(s.keyframe_button),
                    int(s.episode_button),
                ]
            )


class OpenVRDevice:
    """A VIVE controller through SteamVR/OpenVR (`pip install openvr`; SteamVR running).

    Without a headset, set SteamVR's requireHmd to false and forcedDriver to null
    (docs/teleop.md). Poses come from TrackingUniverseStanding (y up).
    """

    def __init__(self, controller_index: int | None = None) -> None:
        try:
            import openvr
        except ImportError as exc:
            raise RuntimeError(
                'the openvr Python package is not installed: '
                'pip install openvr==2.12.1401 (and start SteamVR)'
            ) from exc
        self._vr_module = openvr
        self._vr = openvr.init(openvr.VRApplication_Other)
        self.index = controller_index if controller_index is not None else self._find()

    def _find(self) -> int:
        vr = self._vr_module
        for i in range(vr.k_unMaxTrackedDeviceCount):
            if self._vr.getTrackedDeviceClass(i) == vr.TrackedDeviceClass_Controller:
                return i
        raise RuntimeError('OpenVR found no controller: is it switched on and paired?')

    def read(self) -> ControllerSample:
        """Poll pose and buttons of the controller."""
        vr = self._vr_module
        poses = self._vr.getDeviceToAbsoluteTrackingPose(
            vr.TrackingUniverseStanding, 0, vr.k_unMaxTrackedDeviceCount
        )
        p = poses[self.index]
        pose = np.eye(4)
        m = p.mDeviceToAbsoluteTracking
        # Convert from the 3x4 matrix ourselves (triad_openvr's quaternion helper is unstable
        # near 180 degrees).
        pose[:3, :] = np.array([[m[r][c] for c in range(4)] for r in range(3)])
        ok, state = self._vr.getControllerState(self.index)
        pressed = state.ulButtonPressed if ok else 0

        def button(b):
            return bool(pressed & (1 << b))

        return ControllerSample(
            time.monotonic(),
            pose,
            bool(p.bPoseIsValid),
            bool(p.bDeviceIsConnected),
            button(vr.k_EButton_Grip),
            float(state.rAxis[1].x) if ok else 0.0,
            button(vr.k_EButton_ApplicationMenu),
            button(vr.k_EButton_SteamVR_Touchpad),
        )

    def pulse(self, seconds: float) -> None:
        """Haptic pulse (OpenVR caps one pulse at ~4 ms; longer ones need repeats)."""
        self._vr.triggerHapticPulse(self.index, 0, int(min(seconds, 0.0039) * 1e6))

    def close(self) -> None:
        """Shut OpenVR down."""
        self._vr_module.shutdown()
