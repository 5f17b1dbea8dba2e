"""Poses as 4x4 homogeneous transforms (no ROS): metres, quaternions x, y, z, w."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation


def pose_matrix(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """Return T_parent_child (4x4 float64) of a position (m) and a quaternion (x, y, z, w).

    The quaternion is normalised by scipy; callers check its norm first where a far-from-unit
    value is an input error.
    """
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quaternion_xyzw, dtype=np.float64)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T
