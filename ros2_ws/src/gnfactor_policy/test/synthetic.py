"""Test helpers: small synthetic episodes (tests only); observations come from perception."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gnfactor_perception.calibration import look_at
from gnfactor_policy.data import CameraView, Episode, Frame


def plane_view(
    width=32, height=24, depth=0.9, eye=(0.7, 0.0, 1.0), target=(0.7, 0.0, 0.0), seed=0
) -> CameraView:
    """Make a camera view of a fronto-parallel plane at a fixed optical depth, random colours."""
    rng = np.random.default_rng(seed)
    f = width * 0.9
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    d = np.full((height, width), depth, np.float32)
    return CameraView(rgb, d, K, look_at(eye, target, up=(0.0, 1.0, 0.0)))  # image x = world x


def synthetic_episode(n=30, seed=0, instruction='pick up the red block', mark=None) -> Episode:
    """Arm moves, stops at frame 10, closes the gripper at 15, moves, stops at 24, ends at n-1."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        moving = not (9 <= i <= 11 or 22 <= i <= 25)
        vel = rng.uniform(0.3, 0.6, 6) if moving else np.zeros(6)
        grip = 0.0 if i < 15 else 0.85
        pos = np.array([0.5 + 0.01 * i, 0.0, 0.3])
        quat = Rotation.from_euler('xyz', [180.0, 0.0, 3.0 * i], degrees=True).as_quat()
        frames.append(
            Frame(
                joint_positions=np.zeros(6),
                joint_velocities=vel,
                gripper_joint=grip,
                finger_positions=np.array([grip, grip]),
                tcp_position=pos,
                tcp_quaternion=quat,
                views=[plane_view(seed=seed * 100 + i)],
                keyframe_mark=bool(mark is not None and i in mark),
            )
        )
    return Episode(instruction=instruction, frames=frames, name=f'synthetic_{seed}')


def tiny_vae_dir(d):
    """Save a randomly initialised diffusers AutoencoderKL (16-channel features) in d/vae."""
    import torch
    from diffusers import AutoencoderKL

    torch.manual_seed(0)
    AutoencoderKL(
        block_out_channels=(8, 16),
        down_block_types=('DownEncoderBlock2D',) * 2,
        up_block_types=('UpDecoderBlock2D',) * 2,
        latent_channels=4,
        norm_num_groups=4,
        layers_per_block=1,
    ).save_pretrained(str(d / 'vae'))
    return d
