"""`ros2 run vive_teleop calibrate --out vr_calibration.yaml`: the VR -> link_base rotation.

Procedure: hold the grip and move the controller about 20-30 cm along the robot's +x axis
(away from the base, in a straight line), release; then hold the grip and move it along the
robot's +y axis (to the robot's left), release. The two displacements give R_base_vr
(teleop_mapping.calibrate_rotation), written as a YAML file for `teleop`'s
vr_calibration_file. Works with `--device replay --replay-file F` too.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .controller_device import OpenVRDevice, ReplayDevice
from .teleop_mapping import ControllerSample, calibrate_rotation, save_vr_calibration


def grip_strokes(samples: list[ControllerSample]) -> list[np.ndarray]:
    """Displacements (VR frame, m) from each grip press to its release, valid samples only."""
    strokes, start = [], None
    for s in samples:
        if not (s.valid and s.connected and np.all(np.isfinite(s.pose))):
            continue
        if s.grip and start is None:
            start = s.pose[:3, 3].copy()
        elif not s.grip and start is not None:
            strokes.append(s.pose[:3, 3] - start)
            start = None
    return strokes


def main(argv=None) -> int:
    """Record two grip strokes and write the calibration file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', required=True, help='calibration YAML to write')
    parser.add_argument('--device', choices=['openvr', 'replay'], default='openvr')
    parser.add_argument('--replay-file', help='controller CSV for --device replay')
    parser.add_argument('--timeout', type=float, default=120.0, help='s to wait for 2 strokes')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    device = ReplayDevice(args.replay_file) if args.device == 'replay' else OpenVRDevice()
    print('Hold grip, move ~25 cm along robot +x, release; then the same along robot +y.')
    samples: list[ControllerSample] = []
    deadline = time.monotonic() + args.timeout
    try:
        while time.monotonic() < deadline and len(grip_strokes(samples)) < 2:
            samples.append(device.read())
            if isinstance(device, ReplayDevice) and device.finished:
                samples.append(device.read())
                break
            time.sleep(1 / 90)
    finally:
        device.close()
    strokes = grip_strokes(samples)
    if len(strokes) < 2:
        print(f'error: saw {len(strokes)} grip stroke(s), need 2', file=sys.stderr)
        return 1
    try:
        R = calibrate_rotation(strokes[0], strokes[1])
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    save_vr_calibration(args.out, R)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
