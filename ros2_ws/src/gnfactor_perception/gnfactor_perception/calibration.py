"""Camera extrinsics files: the colour optical frame's pose in link_base (no ROS).

Format (docs/interfaces.md, "Camera calibration file"):
    parent_frame: link_base
    child_frame: camera_color_optical_frame
    translation: [x, y, z]        # metres, in link_base
    rotation_xyzw: [qx, qy, qz, qw]   # unit quaternion, link_base <- optical frame

The sim writes its camera's file with `save_camera_extrinsics`; hand-eye calibration writes the
real one; the voxelizer reads them with `load_camera_extrinsics` at start-up.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from gnfactor_common.geometry import pose_matrix

PARENT_FRAME = 'link_base'
CHILD_FRAME = 'camera_color_optical_frame'
# A hand-typed quaternion with 4 decimals is within this of unit norm; it is then normalised.
QUATERNION_NORM_TOLERANCE = 1e-3


class CalibrationError(ValueError):
    """A calibration file is missing or malformed; the message names the file and the field."""


def extrinsics_matrix(
    translation: Sequence[float], rotation_xyzw: Sequence[float], where: str = 'extrinsics'
) -> np.ndarray:
    """T_base_optical (4x4 float64, metres) from a translation and a near-unit xyzw quaternion.

    Raises CalibrationError naming `where` and the field when a value is missing, not finite
    or the quaternion norm is not within 1e-3 of 1.
    """
    t = _vector(translation, 3, where, 'translation', '[x, y, z]')
    q = _vector(rotation_xyzw, 4, where, 'rotation_xyzw', '[qx, qy, qz, qw]')
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise CalibrationError(
            f'{where}: rotation_xyzw {q.tolist()} has norm {norm:.6f}, '
            f'expected a unit quaternion (x, y, z, w)'
        )
    return pose_matrix(t, q / norm)


def _vector(value: Any, n: int, where: str, field: str, form: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (n,) or not np.all(np.isfinite(v)):
        raise CalibrationError(f'{where}: {field} must be {n} finite numbers {form}, got {value!r}')
    return v


def save_camera_extrinsics(
    path: str | Path, translation: Sequence[float], rotation_xyzw: Sequence[float]
) -> None:
    """Write the colour optical frame's pose in link_base (metres, unit quaternion xyzw) to `path`.

    Validated like `load_camera_extrinsics`; written atomically (temporary file + rename) so a
    reader never sees half a file.
    """
    path = Path(path)
    extrinsics_matrix(translation, rotation_xyzw, str(path))
    data = {
        'parent_frame': PARENT_FRAME,
        'child_frame': CHILD_FRAME,
        'translation': [float(v) for v in translation],
        'rotation_xyzw': [float(v) for v in rotation_xyzw],
    }
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', dir=path.parent or '.')
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_camera_extrinsics(path: str | Path) -> np.ndarray:
    """T_base_optical (4x4 float64, metres) from a calibration file.

    Raises CalibrationError saying what is wrong: no such file, not YAML, not a mapping,
    parent_frame other than link_base, child_frame not a name, translation / rotation_xyzw
    missing, not finite or not a unit quaternion.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f'camera calibration file {path} does not exist')
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise CalibrationError(
            f'camera calibration file {path} cannot be read as YAML: {exc}'
        ) from None
    if not isinstance(data, dict):
        raise CalibrationError(
            f'camera calibration file {path}: expected a mapping with '
            f'parent_frame, child_frame, translation, rotation_xyzw'
        )
    if data.get('parent_frame', PARENT_FRAME) != PARENT_FRAME:
        raise CalibrationError(
            f'{path}: parent_frame must be {PARENT_FRAME}, got {data["parent_frame"]!r}'
        )
    child = data.get('child_frame', CHILD_FRAME)
    if not isinstance(child, str) or not child:
        raise CalibrationError(f'{path}: child_frame must be a frame name, got {child!r}')
    for field in ('translation', 'rotation_xyzw'):
        if field not in data:
            raise CalibrationError(f'{path}: missing {field}')
    return extrinsics_matrix(data['translation'], data['rotation_xyzw'], str(path))


def look_at(
    eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """T_base_optical (4x4) of a camera at `eye` looking at `target` (link_base, m).

    Optical z points at the target, x is right and y down in the image with `up` up.
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError('look_at: view direction is parallel to up')
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T
