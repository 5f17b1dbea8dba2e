"""Camera extrinsics files: the colour optical frame's pose in link_base (no ROS).

Format (docs/interfaces.md, "Camera calibration file"):
    parent_frame: link_base
    child_frame: camera_color_optical_frame
    translation: [x, y, z]        # metres
    rotation_xyzw: [qx, qy, qz, qw]
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import yaml
from scipy.spatial.transform import Rotation


def save_camera_extrinsics(path: str | Path, translation: Sequence[float],
                           rotation_xyzw: Sequence[float]) -> None:
    """Write the optical frame pose in link_base (metres, unit quaternion xyzw) to `path`."""
    data = {'parent_frame': 'link_base', 'child_frame': 'camera_color_optical_frame',
            'translation': [float(v) for v in translation],
            'rotation_xyzw': [float(v) for v in rotation_xyzw]}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


def load_camera_extrinsics(path: str | Path) -> np.ndarray:
    """T_base_optical (4x4, metres) from a calibration file; ValueError saying what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'camera calibration file {path} does not exist')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f'camera calibration file {path} is not valid YAML: {exc}') from exc
    if not isinstance(data, dict):
        raise ValueError(f'camera calibration file {path}: expected a mapping')
    if data.get('parent_frame', 'link_base') != 'link_base':
        raise ValueError(f"{path}: parent_frame must be link_base, got {data['parent_frame']!r}")
    t = np.asarray(data.get('translation', []), float)
    q = np.asarray(data.get('rotation_xyzw', []), float)
    if t.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(t)) or \
            not np.all(np.isfinite(q)):
        raise ValueError(f'{path}: needs translation [x, y, z] and rotation_xyzw [x, y, z, w]')
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise ValueError(f'{path}: rotation_xyzw has norm {norm:.4f}, expected a unit quaternion')
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
    T[:3, 3] = t
    return T
